"""Peak matching in a (squared envelope) spectrum against expected defect frequencies.

A defect family is a fundamental f0 and its harmonics, and for modulated faults sidebands at ±fm around
each harmonic: BPFI ± fr (the inner-race spall turns through the load zone once per revolution), 2·BSF ±
FTF (the spalled ball is carried round by the cage) (Randall & Antoni, MSSP 25 (2011) 485, §2 and
Fig. 5). Rolling elements slip, so the real fault rate differs from the kinematic one by a random 1–2 %
(ibid. §2.2): the fundamental is searched within ``±tolerance·f0`` and the harmonics are anchored on the
fundamental found (a slip scales all harmonics alike), which stops, e.g., 3·BPFO wandering onto 2·BPFI.

Each line is judged against a robust local noise floor, the median amplitude over a window around it that
excludes the search region itself; ``snr`` is the amplitude ratio line / floor. For envelope noise the
amplitude is Rayleigh-distributed, so a noise bin exceeds 3× its median with probability
exp(−(1.177·3)²/2) ≈ 2·10⁻³ and 4× with ≈ 1.5·10⁻⁵.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from monitor.dsp.jit import LazyKernel
from simulator.errors import InputError


MAX_SNR = 1e9


@dataclass(frozen=True)
class Line:
    """A matched spectral line.

    Attributes
    ----------
    name : str
        e.g. ``bpfi*2`` (2nd harmonic) or ``bpfi*1-fr`` (lower shaft sideband of the fundamental).
    expected_hz : float
        Where it should be (kinematics, or anchored on the fundamental found for harmonics/sidebands).
    found_hz : float
        Where the largest bin of the search region is.
    amplitude : float
        Spectrum amplitude there (units of the spectrum).
    floor : float
        Robust local noise floor (median amplitude around it).
    snr : float
        ``amplitude / floor`` (linear amplitude ratio).
    """

    name: str
    expected_hz: float
    found_hz: float
    amplitude: float
    floor: float
    snr: float

    @property
    def snr_db(self) -> float:
        return 20.0 * math.log10(max(self.snr, 1e-12))


@dataclass(frozen=True)
class FamilyMatch:
    """A defect family matched in a spectrum: its harmonics and their sidebands."""

    name: str
    expected_hz: float
    harmonics: tuple[Line, ...]
    sidebands: tuple[Line, ...]

    @property
    def slip(self) -> float:
        """Relative deviation of the fundamental found from the expected one."""
        return self.harmonics[0].found_hz / self.expected_hz - 1.0

    @property
    def lines(self) -> tuple[Line, ...]:
        return self.harmonics + self.sidebands


def floor_curve(amplitude: np.ndarray, block_bins: int) -> np.ndarray:
    """Robust noise floor of a whole spectrum: medians of consecutive blocks of ``block_bins`` bins,
    linearly interpolated between block centres (shape like ``amplitude``).

    One vectorised median instead of one per line: the median of a block is untouched by lines that
    fill less than half of it (a line with Hann leakage and ×2 padding spans ~6 bins; blocks are ≥ 32).
    """
    a = np.asarray(amplitude, dtype=float)
    b = max(4, int(block_bins))
    nb = a.size // b
    if nb < 2:
        return np.full(a.size, float(np.median(a)))
    # Sorting the short rows is ~7x faster than np.median's partition-based path for this shape.
    srt = np.sort(a[: nb * b].reshape(nb, b), axis=1)
    med = 0.5 * (srt[:, (b - 1) // 2] + srt[:, b // 2])
    if not np.isfinite(med).all():  # NaN/inf medians: np.interp's own special cases decide
        centres = (np.arange(nb) + 0.5) * b - 0.5
        return np.interp(np.arange(a.size, dtype=float), centres, med)
    return _interp_block_centres(med, b, a.size)


def _interp_block_centres(med: np.ndarray, b: int, size: int) -> np.ndarray:
    """``np.interp(arange(size), centres, med)`` for the block centres c_j = j·b + (b − 1)/2 of
    `floor_curve`, bit for bit, ~4x faster (np.interp binary-searches every one of the ``size`` points).

    The same arithmetic as np.interp's: the value ``med[0]`` left of c_0 and ``med[-1]`` from the last
    centre on; in between, for c_j ≤ x < c_{j+1}, ``med[j]`` at x = c_j, else ``slope_j·(x − c_j) + med[j]``
    with ``slope_j = (med[j+1] − med[j]) / (c_{j+1} − c_j)``. The centres are uniform, so x − c_j takes the
    same b values in every block, all exact (small half-integers), as is c_{j+1} − c_j = b. Finite
    ``med`` only (np.interp retries NaN results another way).
    """
    out = np.empty(size)
    s = b // 2  # the first integer ≥ c_0
    stop = s + (med.size - 1) * b  # the first integer ≥ the last centre
    out[:s] = med[0]
    slope = (med[1:] - med[:-1]) / float(b)
    seg = out[s:stop].reshape(med.size - 1, b)
    np.multiply(slope[:, None], np.arange(s, s + b) - 0.5 * (b - 1), out=seg)
    seg += med[:-1, None]
    if b % 2:  # odd blocks: x = c_j falls on a sample, where np.interp takes med[j] itself
        seg[:, 0] = med[:-1]
    out[stop:] = med[-1]
    return out


def local_floor(freqs_hz: np.ndarray, amplitude: np.ndarray, f_hz: float, half_width_hz: float,
                guard_hz: float) -> float:
    """Median of ``amplitude`` over ``|f − f_hz| ≤ half_width_hz`` excluding ``|f − f_hz| < guard_hz``.

    Assumes a uniform grid starting at 0 Hz (as `EnvelopeSpectrum` has). Returns NaN if nothing is left.
    """
    step = freqs_hz[1] - freqs_hz[0]
    lo = max(1, int(math.floor((f_hz - half_width_hz) / step)))
    hi = min(amplitude.size, int(math.ceil((f_hz + half_width_hz) / step)) + 1)
    glo = max(lo, int(math.ceil((f_hz - guard_hz) / step)))
    ghi = min(hi, int(math.floor((f_hz + guard_hz) / step)) + 1)
    ring = np.concatenate([amplitude[lo:glo], amplitude[ghi:hi]])
    if ring.size < 4:
        return float("nan")
    return _median(ring)


def _median(a: np.ndarray) -> float:
    """``np.median`` of a 1-D array it may reorder, bit-identical (the same partition and (a + b)/2 of the
    two middle values), without its generic axis/NaN wrapper: ~5x faster for the few hundred bins of a
    floor, which `match_family` takes for every line."""
    n = a.size
    if np.isnan(a).any():
        return float("nan")
    h = n // 2
    if n % 2:
        a.partition(h)
        return float(a[h])
    a.partition((h - 1, h))
    return float((a[h - 1] + a[h]) / 2.0)


def peak_near(freqs_hz: np.ndarray, amplitude: np.ndarray, f_hz: float, tol_hz: float) -> tuple[float, float]:
    """(frequency, amplitude) of the largest bin within ``f_hz ± tol_hz`` (uniform grid from 0 Hz)."""
    step = freqs_hz[1] - freqs_hz[0]
    lo = max(1, int(math.floor((f_hz - tol_hz) / step)))
    hi = min(amplitude.size, int(math.ceil((f_hz + tol_hz) / step)) + 1)
    if hi <= lo:
        return float("nan"), float("nan")
    i = lo + int(np.argmax(amplitude[lo:hi]))
    return float(freqs_hz[i]), float(amplitude[i])


def match_family(
    freqs_hz: np.ndarray, amplitude: np.ndarray, name: str, f0_hz: float, *, harmonics: int = 3,
    tolerance: float = 0.03, sideband_hz: float | None = None, sideband_name: str = "fr",
    resolution_hz: float | None = None, floor: np.ndarray | None = None,
) -> FamilyMatch:
    """Match the family ``name`` (fundamental ``f0_hz``) in a spectrum.

    Parameters
    ----------
    freqs_hz, amplitude : ndarray, shape (k,)
        A one-sided spectrum on a uniform grid from 0 Hz (e.g. `EnvelopeSpectrum`).
    f0_hz : float
        Kinematic fundamental in Hz.
    harmonics : int
        Number of harmonics (1 = the fundamental only).
    tolerance : float
        Relative slip tolerance of the fundamental (0.03 = ±3 %).
    sideband_hz : float, optional
        Modulation frequency of the ±1 sidebands around each harmonic (fr for BPFI, FTF for 2·BSF).
    resolution_hz : float, optional
        True frequency resolution of the spectrum (fs/n of the record); default the grid step. Harmonics
        and sidebands are searched within ±1.5 resolution bins of their anchored position.
    floor : ndarray, shape (k,), optional
        A precomputed noise floor (`floor_curve`); default a local median around each line.

    Returns
    -------
    FamilyMatch
        Lines beyond the spectrum's range are omitted (a family always has its fundamental, or raises).

    Notes
    -----
    All lines of the family are found in one compiled pass (`_compile_family_kernel`: the same peak search,
    the same ring of bins and its median by selection instead of numpy's partition, the same float64
    arithmetic), bit for bit the numbers of `_match_family_numpy`, the line-by-line form with `peak_near`
    and `local_floor` (tests/monitor/dsp/test_peaks_fast.py), ~3x faster (~15 µs a family against ~55).
    The first call in a process loads the kernel from numba's disk cache (compiles it once, ~2 s):
    `warm_up` does it at start-up. Inputs other than float64 arrays and Python/np.float64 numbers take
    the numpy form.
    """
    if not ((math.isfinite(f0_hz) if type(f0_hz) is float else np.isfinite(f0_hz)) and f0_hz > 0):
        raise InputError(f"expected frequency must be positive, got {f0_hz!r}")
    kernel = _FAMILY_KERNEL.get()
    args = _kernel_args(kernel, freqs_hz, amplitude, f0_hz, harmonics, tolerance, sideband_hz, resolution_hz, floor)
    if args is None or type(name) is not str or type(sideband_name) is not str:
        return _match_family_numpy(freqs_hz, amplitude, name, f0_hz, harmonics=harmonics, tolerance=tolerance,
                                   sideband_hz=sideband_hz, sideband_name=sideband_name,
                                   resolution_hz=resolution_hz, floor=floor)
    out = np.empty((max(int(harmonics), 1) * 3, 6))
    status, nh, n = kernel(*args, out)
    if status == -1:
        f_top = float(freqs_hz[-1])
        raise InputError(f"{name} at {f0_hz:.4g} Hz lies outside the spectrum (up to {f_top:.4g} Hz)")
    if status < 0:  # an input the kernel does not decide (NaN positions, an empty search region): as before
        return _match_family_numpy(freqs_hz, amplitude, name, f0_hz, harmonics=harmonics, tolerance=tolerance,
                                   sideband_hz=sideband_hz, sideband_name=sideband_name,
                                   resolution_hz=resolution_hz, floor=floor)
    names = _line_names(name, sideband_name, int(harmonics))
    lines = [Line(names[int(r[5])], r[0], r[1], r[2], r[3], r[4]) for r in out[:n].tolist()]
    return FamilyMatch(name, float(f0_hz), tuple(lines[:nh]), tuple(lines[nh:]))


@functools.lru_cache(maxsize=256)
def _line_names(name: str, sideband_name: str, harmonics: int) -> tuple[str, ...]:
    """Line names by the kernel's code 3·(h − 1) + (0 harmonic h, 1 its lower, 2 its upper sideband)."""
    return tuple(f"{name}*{h}{tag}" for h in range(1, max(harmonics, 1) + 1)
                 for tag in ("", f"-{sideband_name}", f"+{sideband_name}"))


_nb_median = _nb_line = None  # set by _compile_family_kernel


def warm_up() -> None:
    """Load (or compile, cached on disk) the family kernel now, so that the first window does not pay it."""
    f = np.arange(512) * 0.5
    a = np.ones(512)
    match_family(f, a, "x", 50.0, harmonics=2, sideband_hz=5.0)
    match_family(f, a, "x", 50.0, harmonics=2, sideband_hz=5.0, floor=a)


def _plain(v) -> bool:
    return type(v) is float or type(v) is int or type(v) is np.float64


def _kernel_args(kernel, freqs_hz, amplitude, f0_hz, harmonics, tolerance, sideband_hz, resolution_hz, floor):
    """The kernel's arguments, computed exactly as `_match_family_numpy` computes them, or None if the inputs
    need the numpy form to give the same numbers and errors (other dtypes, non-float Python numbers whose
    arithmetic would differ, non-finite parameters, mismatched arrays)."""
    if kernel is False:
        return None
    if not (type(freqs_hz) is np.ndarray and type(amplitude) is np.ndarray and freqs_hz.ndim == 1
            and amplitude.ndim == 1 and freqs_hz.size == amplitude.size and amplitude.size >= 2
            and freqs_hz.dtype == np.float64 and amplitude.dtype == np.float64
            and freqs_hz.flags.c_contiguous and amplitude.flags.c_contiguous):
        return None
    if floor is None:
        fl_arr, use_floor = amplitude, False
    elif (type(floor) is np.ndarray and floor.ndim == 1 and floor.size >= 1 and floor.dtype == np.float64
          and floor.flags.c_contiguous):
        fl_arr, use_floor = floor, True
    else:
        return None
    if not (_plain(f0_hz) and _plain(tolerance) and (resolution_hz is None or _plain(resolution_hz))
            and (sideband_hz is None or _plain(sideband_hz)) and isinstance(harmonics, (int, np.integer))):
        return None
    # .item(): the same doubles as float(freqs_hz[1] - freqs_hz[0]), without numpy scalars.
    step = freqs_hz.item(1) - freqs_hz.item(0)
    res = step if resolution_hz is None else float(resolution_hz)
    f_top = freqs_hz.item(-1)
    half_width = max(40.0 * res, 0.2 * f0_hz)
    search0 = max(tolerance * f0_hz, 1.5 * res)
    sb = float(sideband_hz) if sideband_hz is not None and sideband_hz > 0 else 0.0
    # An int search width (an int tolerance times an int f0) is exact integer arithmetic in the numpy form;
    # everything else here is a float (np.float64 is one: the same double arithmetic). A finite sum means
    # every term is finite.
    if not (isinstance(search0, float) and step > 0 and math.isfinite(step + res + f_top + half_width + search0 + sb)):
        return None
    return (freqs_hz, amplitude, fl_arr, use_floor, float(f0_hz), int(harmonics), float(search0), 1.5 * res,
            sb, res, float(half_width), f_top, step)


def _compile_family_kernel():
    # The kernels call each other through module globals, not closure cells: numba's disk cache keys a
    # closure on its cells' contents, and a dispatcher in a cell would make every process recompile (~2 s).
    global _nb_median, _nb_line
    from numba import njit

    @njit(cache=True, nogil=True)
    def median_inplace(a, n):
        """np.median of a[:n] (reordered; no NaN in it): quickselect of the middle order statistic(s), whose
        value does not depend on the selection algorithm."""
        h = n // 2
        lo = 0
        hi = n - 1
        while hi > lo:
            pivot = a[(lo + hi) >> 1]
            i = lo
            j = hi
            while i <= j:
                while a[i] < pivot:
                    i += 1
                while a[j] > pivot:
                    j -= 1
                if i <= j:
                    t = a[i]
                    a[i] = a[j]
                    a[j] = t
                    i += 1
                    j -= 1
            if h <= j:
                hi = j
            elif h >= i:
                lo = i
            else:
                break
        # Now a[:h] <= a[h] <= a[h+1:].
        if n % 2:
            return a[h]
        m = a[0]
        for i in range(1, h):
            if a[i] > m:
                m = a[i]
        return (m + a[h]) / 2.0

    @njit(cache=True, nogil=True)
    def one_line(freqs, amp, floor, use_floor, buf, expected, search, res, half_width, f_top, step, row, out):
        """Line at ``expected`` into out[row, :5]: 1 written, 0 outside the spectrum, -2 undecided."""
        if not (abs(expected) < np.inf):
            return -2
        if expected + search + half_width > f_top or expected - search <= 0:
            return 0
        size = amp.size
        # peak_near
        lo = max(1, int(math.floor((expected - search) / step)))
        hi = min(size, int(math.ceil((expected + search) / step)) + 1)
        if hi <= lo:
            return -2
        i = lo
        m = amp[lo]
        if not np.isnan(m):
            for j in range(lo + 1, hi):
                v = amp[j]
                if np.isnan(v):
                    i = j
                    break
                if v > m:
                    m = v
                    i = j
        found = freqs[i]
        a = amp[i]
        if use_floor:
            k = min(floor.size - 1, int(np.rint(found / step)))
            fl = floor[k]
        else:
            # local_floor(expected, half_width, guard = search + 2 res)
            guard = search + 2.0 * res
            lo = max(1, int(math.floor((expected - half_width) / step)))
            hi = min(size, int(math.ceil((expected + half_width) / step)) + 1)
            glo = max(lo, int(math.ceil((expected - guard) / step)))
            ghi = min(hi, int(math.floor((expected + guard) / step)) + 1)
            if glo < 0 or ghi < 0:
                return -2  # negative slice bounds: leave them to numpy
            n = 0
            nan = False
            for j in range(lo, min(glo, size)):
                v = amp[j]
                nan |= v != v
                buf[n] = v
                n += 1
            for j in range(ghi, hi):
                v = amp[j]
                nan |= v != v
                buf[n] = v
                n += 1
            fl = _nb_median(buf, n) if n >= 4 and not nan else np.nan
        # min(amp / fl, MAX_SNR) if fl > 0 else (MAX_SNR if amp > 0 else 0.0), NaN ratios kept as min does
        if fl > 0:
            r = a / fl
            snr = MAX_SNR if MAX_SNR < r else r
        else:
            snr = MAX_SNR if a > 0 else 0.0
        out[row, 0] = expected
        out[row, 1] = found
        out[row, 2] = a
        out[row, 3] = fl
        out[row, 4] = snr
        return 1

    _nb_median = median_inplace
    _nb_line = one_line

    @njit(cache=True, nogil=True)
    def kernel(freqs, amp, floor, use_floor, f0, harmonics, search0, narrow, sb, res, half_width, f_top, step,
               out):
        """Rows of out: (expected, found, amplitude, floor, snr, name code (`_line_names`)) — the harmonics,
        then the -/+ sidebands of each. Returns (status, harmonics, rows): status 1 done, -1 the fundamental
        is outside the spectrum, -2 undecided (the numpy form decides)."""
        buf = np.empty(amp.size)
        r = _nb_line(freqs, amp, floor, use_floor, buf, f0, search0, res, half_width, f_top, step, 0, out)
        if r == 0:
            return -1, 0, 0
        if r < 0:
            return r, 0, 0
        out[0, 5] = 0.0
        nh = 1
        anchor = out[0, 1]
        for h in range(2, harmonics + 1):
            r = _nb_line(freqs, amp, floor, use_floor, buf, h * anchor, narrow, res, half_width, f_top, step,
                         nh, out)
            if r < 0:
                return r, 0, 0
            if r == 0:
                break
            out[nh, 5] = 3.0 * (h - 1)
            nh += 1
        row = nh
        if sb > 0:
            for k in range(nh):
                fk = out[k, 1]
                for side in (1, 2):
                    sign = -1.0 if side == 1 else 1.0
                    r = _nb_line(freqs, amp, floor, use_floor, buf, fk + sign * sb, narrow, res, half_width,
                                 f_top, step, row, out)
                    if r < 0:
                        return r, 0, 0
                    if r == 1:
                        out[row, 5] = out[k, 5] + side
                        row += 1
        return 1, nh, row

    return kernel


# False where numba cannot compile (`monitor.dsp.jit`): `match_family` then takes `_match_family_numpy`.
_FAMILY_KERNEL = LazyKernel(_compile_family_kernel)


def _match_family_numpy(
    freqs_hz: np.ndarray, amplitude: np.ndarray, name: str, f0_hz: float, *, harmonics: int = 3,
    tolerance: float = 0.03, sideband_hz: float | None = None, sideband_name: str = "fr",
    resolution_hz: float | None = None, floor: np.ndarray | None = None,
) -> FamilyMatch:
    """`match_family`, one line at a time with `peak_near` and `local_floor` (the reference form; used when
    the kernel is not available or the inputs are not plain float64 arrays and Python numbers)."""
    if not (np.isfinite(f0_hz) and f0_hz > 0):
        raise InputError(f"expected frequency must be positive, got {f0_hz!r}")
    step = float(freqs_hz[1] - freqs_hz[0])
    res = step if resolution_hz is None else float(resolution_hz)
    f_top = float(freqs_hz[-1])
    # Floor window: wide enough to hold many noise bins (≥ 40 resolution bins), narrow enough to follow
    # the spectrum's slope (a fifth of the fundamental); guard excludes the search region itself.
    half_width = max(40.0 * res, 0.2 * f0_hz)

    def line(label: str, expected: float, search_hz: float) -> Line | None:
        if expected + search_hz + half_width > f_top or expected - search_hz <= 0:
            return None
        found, amp = peak_near(freqs_hz, amplitude, expected, search_hz)
        if floor is None:
            fl = local_floor(freqs_hz, amplitude, expected, half_width, search_hz + 2.0 * res)
        else:
            fl = float(floor[min(floor.size - 1, int(round(found / step)))])
        # A zero floor (a noise-free synthetic spectrum) caps the SNR at 1e9 (180 dB) so scores and JSON
        # stay finite.
        snr = min(amp / fl, MAX_SNR) if fl > 0 else (MAX_SNR if amp > 0 else 0.0)
        return Line(label, float(expected), found, amp, fl, float(snr))

    fund = line(f"{name}*1", f0_hz, max(tolerance * f0_hz, 1.5 * res))
    if fund is None:
        raise InputError(f"{name} at {f0_hz:.4g} Hz lies outside the spectrum (up to {f_top:.4g} Hz)")
    found = [fund]
    anchor = fund.found_hz
    narrow = 1.5 * res
    for h in range(2, harmonics + 1):
        ln = line(f"{name}*{h}", h * anchor, narrow)
        if ln is None:
            break
        found.append(ln)
    sides: list[Line] = []
    if sideband_hz is not None and sideband_hz > 0:
        for ln in found:
            h = ln.name.rsplit("*", 1)[1]
            for sign, tag in ((-1, "-"), (1, "+")):
                sb = line(f"{name}*{h}{tag}{sideband_name}", ln.found_hz + sign * sideband_hz, narrow)
                if sb is not None:
                    sides.append(sb)
    return FamilyMatch(name, float(f0_hz), tuple(found), tuple(sides))


def refine_frequency(
    freqs_hz: np.ndarray, amplitude: np.ndarray, f0_hz: float, *, tolerance: float = 0.02, harmonics: int = 8,
    min_snr: float = 4.0, floor: np.ndarray | None = None,
) -> tuple[float, float]:
    """Refine a fundamental (e.g. the shaft speed) from a comb of its harmonics in a spectrum.

    Scans scale factors s in ``[1 − tolerance, 1 + tolerance]`` on a grid fine enough for the highest
    harmonic (half a bin) and keeps the s that maximises Σ_h log(amplitude near h·s·f0 / local floor).
    Returns ``(refined_hz, mean_snr)``; if the best comb's mean SNR is below ``min_snr`` (no clear comb),
    returns ``(f0_hz, mean_snr)`` unchanged — the given speed stands. ``floor`` as in `match_family`.
    """
    step = float(freqs_hz[1] - freqs_hz[0])
    hmax = int(min(harmonics, (freqs_hz[-1] * 0.9) // (f0_hz * (1 + tolerance))))
    if hmax < 1:
        raise InputError(f"no harmonic of {f0_hz:.4g} Hz lies inside the spectrum")
    h = np.arange(1, hmax + 1, dtype=float)
    n_grid = int(2 * math.ceil(tolerance * f0_hz * hmax / (0.5 * step))) + 1
    scales = np.linspace(1.0 - tolerance, 1.0 + tolerance, n_grid)
    if floor is None:
        floors = np.array([
            local_floor(freqs_hz, amplitude, k * f0_hz, max(20 * step, 0.3 * f0_hz), tolerance * k * f0_hz + 2 * step)
            for k in h
        ])
    else:
        # Index clipping as np.minimum(np.maximum(...)): what np.clip computes, without its ~2 µs wrapper.
        floors = floor[np.minimum(np.maximum(np.rint(h * f0_hz / step).astype(int), 0), floor.size - 1)]
    floors = np.where(np.isfinite(floors) & (floors > 0), floors, np.nan)
    pos = np.rint(np.outer(scales, h) * f0_hz / step).astype(int)
    pos = np.minimum(np.maximum(pos, 0), amplitude.size - 1)
    # A running max over ±1 bin makes the comb insensitive to where between bins a line falls; taken at
    # the comb's positions only (wrapping at the ends as np.roll would), not over the whole spectrum.
    a = np.asarray(amplitude)
    amp3 = np.maximum(np.maximum(a[pos], a.take(pos - 1, mode="wrap")), a.take(pos + 1, mode="wrap"))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = amp3 / floors[None, :]
        # np.nansum is this: NaN terms (no floor) replaced by 0, then the same sum.
        terms = np.log(np.maximum(ratio, 1e-12))
        score = np.where(np.isnan(terms), 0.0, terms).sum(axis=1)
    # The ±1-bin max makes the score flat over a small plateau of scales: take its centre, not its edge.
    top = np.flatnonzero(score >= score.max() - 1e-9)
    best = int(top[top.size // 2])
    mean_snr = float(np.exp(score[best] / hmax))
    if not mean_snr >= min_snr:
        return float(f0_hz), mean_snr
    return float(scales[best] * f0_hz), mean_snr
