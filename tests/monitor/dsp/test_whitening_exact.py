"""What remove_shaft_harmonics_rfft relies on to take |X| of the bins it reads only: the same value as
the element of |X| of the whole spectrum."""
import numpy as np


def test_abs_of_an_element_does_not_depend_on_its_array():
    # What computing |X| of the bins read only relies on (numpy's complex abs has a SIMD loop and a tail).
    rng = np.random.default_rng(0)
    for scale in (1e-300, 1e-3, 1.0, 1e200):
        z = (rng.normal(size=100_003) + 1j * rng.normal(size=100_003)) * scale
        z[::7] = z[::7].real
        full = np.abs(z)
        idx = rng.integers(0, z.size, 50_000)
        assert np.array_equal(full[idx], np.abs(z[idx]))
        assert all(np.abs(z[i : i + 1])[0] == full[i] for i in idx[:500])
