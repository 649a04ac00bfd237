"""`monitor.dsp.jit.LazyKernel`: compiled once on first use; a compile that fails means the numpy form, for good."""
from monitor.dsp.jit import LazyKernel


def test_compiles_once_on_first_use():
    calls = []
    k = LazyKernel(lambda: calls.append(1) or "kernel")
    assert calls == [] and k.value is None
    assert k.get() == "kernel" and k.get() == "kernel" and calls == [1]


def test_a_failed_compile_is_false_and_not_retried():
    calls = []

    def broken():
        calls.append(1)
        raise RuntimeError("cannot cache function: no locator available")  # numba on a read-only install

    k = LazyKernel(broken)
    assert k.get() is False and k.get() is False and calls == [1]
