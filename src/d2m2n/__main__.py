import sys

from d2m2n.cli.app import main

sys.exit(main())
