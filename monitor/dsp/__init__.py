"""Signal processing as pure array functions (numpydoc with shapes and units), plus the `Block` type.

Imports `simulator` and third-party libraries only; `models` and the rest of `monitor` build on it
(DESIGN.md's direction, checked by tests/test_architecture.py).
"""
