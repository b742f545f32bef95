import os

os.environ.setdefault("MPLBACKEND", "Agg")

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One pytest worker a core: each keeps torch on one thread, or the two workers' thread
    # pools spin against each other on a 2-core machine (docs/notes/journal.md, the suite on two workers).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
