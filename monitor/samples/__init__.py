"""Small excerpts of the CWRU recordings shipped as package data (``bearing-monitor demo``, the README's
examples, tests): see README.md here for their source and `make_samples.py` for how they were cut.

Data, not code: `make_samples.py` imports numpy and scipy only, and nothing of ours imports this package
(the cli finds the files through ``importlib.resources``). Checked by tests/test_architecture.py.
"""
