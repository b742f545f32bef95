import sys

from d2m2n.cli import main

sys.exit(main())
