"""Every figure of the project, with one look: matplotlib (Agg), PNG for files and inline reports.

One module so that the report, the rig's dynamics plots and the response surfaces share colours, fonts
and conventions: each defect family always has the same colour (`FAMILY_COLOURS`), frequencies in Hz on
the x axis, amplitudes labelled with their units. matplotlib is imported on first use only.
"""
from __future__ import annotations

import base64
import io
import itertools
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from simulator.errors import InputError

FAMILY_COLOURS = {"bpfo": "#d62728", "bpfi": "#1f77b4", "two_bsf": "#2ca02c", "ftf": "#9467bd", "shaft": "#7f7f7f"}
FAMILY_LABELS = {"bpfo": "BPFO", "bpfi": "BPFI", "two_bsf": "2×BSF", "ftf": "FTF", "shaft": "shaft"}
FAULT_FAMILY = {"outer_race": "bpfo", "inner_race": "bpfi", "ball": "two_bsf", "cage": "ftf"}
STATE_COLOURS = {"ok": "#2e7d32", "warning": "#ef8f00", "alarm": "#c62828", "unknown": "#616161"}
_RC = {
    "figure.dpi": 100, "savefig.dpi": 100, "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9,
    "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False,
    "legend.fontsize": 8, "legend.frameon": False, "lines.linewidth": 0.8,
}


def pyplot():
    """matplotlib.pyplot on the Agg backend with the project's style applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(_RC)
    return plt


def figure(width_in: float = 9.0, height_in: float = 3.2, nrows: int = 1, ncols: int = 1, **kw):
    plt = pyplot()
    fig, ax = plt.subplots(nrows, ncols, figsize=(width_in, height_in), **kw)
    return fig, ax


def to_png(fig, path=None) -> bytes:
    """Render a figure to PNG bytes (and write them to ``path`` if given); the figure is closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches=None)
    pyplot().close(fig)
    data = buf.getvalue()
    if path is not None:
        with open(path, "wb") as fh:
            fh.write(data)
    return data


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


def axes_pixel_map(fig, ax) -> dict[str, Any]:
    """How data x maps to image pixels in the PNG: the axes' x limits and its left/right edges in px.

    Embedded next to a figure so that a browser test can check a marker sits at its frequency.
    """
    fig.canvas.draw()
    bbox = ax.get_window_extent()
    return {"xlim": [float(v) for v in ax.get_xlim()], "x0_px": float(bbox.x0), "x1_px": float(bbox.x1),
            "width_px": float(fig.get_figwidth() * fig.dpi), "height_px": float(fig.get_figheight() * fig.dpi),
            "y0_px": float(fig.get_figheight() * fig.dpi - bbox.y1), "y1_px": float(fig.get_figheight() * fig.dpi - bbox.y0)}


def family_markers(freqs: dict[str, float], shaft_hz: float, f_max: float, harmonics: int = 5) -> list[dict]:
    """Marker positions for the defect families: harmonics, and sidebands (BPFI ± fr, 2·BSF ± FTF)."""
    out = []
    for key in ("bpfo", "bpfi", "two_bsf", "ftf"):
        f0 = freqs.get(key)
        if not f0:
            continue
        for m in range(1, harmonics + 1):
            if m * f0 > f_max:
                break
            out.append({"family": key, "name": f"{FAMILY_LABELS[key]}×{m}", "hz": m * f0, "kind": "harmonic"})
            side = shaft_hz if key == "bpfi" else freqs.get("ftf") if key == "two_bsf" else None
            if side:
                for sgn in (-1, 1):
                    out.append({"family": key, "name": f"{FAMILY_LABELS[key]}×{m}{'+' if sgn > 0 else '−'}",
                                "hz": m * f0 + sgn * side, "kind": "sideband"})
    return out


def envelope_spectrum(freqs_hz, amplitude, *, frequencies: dict[str, float], shaft_hz: float,
                      evidence: Sequence[dict] = (), title: str = "", units: str = "(m/s²)²",
                      f_max: float | None = None):
    """The squared envelope spectrum with every family's harmonics and sidebands marked and labelled,
    and the matched lines of the verdict circled. Returns (fig, ax, markers)."""
    f = np.asarray(freqs_hz)
    a = np.asarray(amplitude)
    f_max = f_max or float(f[-1])
    sel = f <= f_max
    fig, ax = figure(9.0, 3.6)
    ax.plot(f[sel], a[sel], color="#1b1f24", lw=0.7, label="squared envelope spectrum")
    markers = family_markers(frequencies, shaft_hz, f_max)
    top = float(a[sel][1:].max()) if sel.sum() > 1 else 1.0
    labelled = set()
    for mk in markers:
        colour = FAMILY_COLOURS[mk["family"]]
        harmonic = mk["kind"] == "harmonic"
        ax.axvline(mk["hz"], color=colour, lw=0.9 if harmonic else 0.5, ls="--" if harmonic else ":",
                   alpha=0.9 if harmonic else 0.6,
                   label=FAMILY_LABELS[mk["family"]] if harmonic and mk["family"] not in labelled else None)
        if harmonic:
            labelled.add(mk["family"])
            ax.text(mk["hz"], top * 1.04, mk["name"], color=colour, fontsize=6.5, rotation=90, ha="center", va="bottom")
    for ev in evidence:
        y = float(np.interp(ev["found_hz"], f, a))
        ax.plot([ev["found_hz"]], [y], "o", mfc="none", mec="#ff7f0e", mew=1.5, ms=8)
    if evidence:
        ax.plot([], [], "o", mfc="none", mec="#ff7f0e", mew=1.5, label="matched lines")
    ax.set_xlim(0, f_max)
    ax.set_ylim(0, top * 1.35)
    ax.set_xlabel("frequency, Hz")
    ax.set_ylabel(f"amplitude, {units}")
    ax.set_title(title or "Squared envelope spectrum")
    # The legend goes under the axes: inside it would hide the markers' labels.
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=7)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig, ax, markers


def amplitude_spectrum(x: np.ndarray, fs: float, *, units: str = "m/s²", title: str = "", marks: dict[str, float] | None = None):
    """One-sided amplitude spectrum (Hann, amplitude-calibrated), log scale."""
    x = np.asarray(x, dtype=float)
    w = np.hanning(x.size)
    spec = np.abs(np.fft.rfft((x - x.mean()) * w)) * 2 / w.sum()
    f = np.fft.rfftfreq(x.size, 1 / fs)
    fig, ax = figure(9.0, 3.0)
    ax.semilogy(f, np.maximum(spec, 1e-12), color="#1b1f24", lw=0.6)
    for key, hz in (marks or {}).items():
        ax.axvline(hz, color=FAMILY_COLOURS.get(key, "#7f7f7f"), ls="--", lw=0.8, label=FAMILY_LABELS.get(key, key))
    if marks:
        ax.legend(loc="upper right", ncol=4)
    ax.set_xlim(0, fs / 2)
    ax.set_xlabel("frequency, Hz")
    ax.set_ylabel(f"amplitude, {units}")
    ax.set_title(title or "Spectrum")
    fig.tight_layout()
    return fig, ax


def waveform(x: np.ndarray, fs: float, *, seconds: float = 0.2, units: str = "m/s²", title: str = ""):
    x = np.asarray(x, dtype=float)
    n = min(x.size, max(2, int(seconds * fs)))
    t = np.arange(n) / fs * 1e3
    fig, ax = figure(9.0, 2.4)
    ax.plot(t, x[:n], color="#1b1f24", lw=0.6)
    ax.set_xlabel("time, ms")
    ax.set_ylabel(units)
    ax.set_title(title or f"Waveform, first {n / fs * 1e3:.0f} ms")
    fig.tight_layout()
    return fig, ax


def spectrogram(x: np.ndarray, fs: float, *, title: str = "", band_hz: tuple[float, float] | None = None):
    from scipy import signal

    x = np.asarray(x, dtype=float)
    nper = int(min(x.size // 8, 2 ** int(np.log2(max(64, fs / 50)))))
    f, t, s = signal.spectrogram(x - x.mean(), fs=fs, nperseg=max(nper, 16), noverlap=max(nper, 16) // 2)
    fig, ax = figure(9.0, 3.0)
    mesh = ax.pcolormesh(t, f, 10 * np.log10(np.maximum(s, 1e-20)), shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="dB")
    if band_hz:
        for edge in band_hz:
            ax.axhline(edge, color="w", ls="--", lw=0.8)
    ax.set_xlabel("time, s")
    ax.set_ylabel("frequency, Hz")
    ax.set_title(title or "Spectrogram" + (" (dashed: demodulation band)" if band_hz else ""))
    ax.grid(False)
    fig.tight_layout()
    return fig, ax


def kurtogram(kg, fs: float, *, title: str = ""):
    """The fast kurtogram: spectral kurtosis per level and band, the chosen band outlined."""
    fig, ax = figure(9.0, 3.4)
    plt = pyplot()
    levels = list(kg.levels)
    vmax = max(float(np.nanmax(s)) if np.isfinite(s).any() else 0.0 for s in kg.sk) or 1.0
    cmap = plt.get_cmap("magma")
    for i, (lev, sk) in enumerate(zip(levels, kg.sk)):
        width = fs / 2 / len(sk)
        for j, v in enumerate(sk):
            colour = "#eeeeee" if not np.isfinite(v) else cmap(max(0.0, float(v)) / vmax)
            ax.add_patch(plt.Rectangle((j * width, i - 0.5), width, 1.0, color=colour, lw=0))
    chosen = levels.index(kg.level)
    ax.add_patch(plt.Rectangle((kg.band_hz[0], chosen - 0.5), kg.band_hz[1] - kg.band_hz[0], 1.0,
                               fill=False, ec="#00bcd4", lw=2.0))
    ax.set_xlim(0, fs / 2)
    ax.set_ylim(len(levels) - 0.5, -0.5)
    ax.set_yticks(range(len(levels)))
    ax.set_yticklabels([f"{lv:g}" for lv in levels])
    ax.set_xlabel("frequency, Hz")
    ax.set_ylabel("level")
    ax.grid(False)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=ax, label="spectral kurtosis")
    ax.set_title(title or f"Fast kurtogram: band {kg.band_hz[0]:.0f}–{kg.band_hz[1]:.0f} Hz, SK {kg.max_sk:.2f}")
    fig.tight_layout()
    return fig, ax


def band_scan(scan, *, title: str = ""):
    """A `monitor.analysis.bandscan.BandScan`: each family's evidence against the band's centre frequency (marker
    size by band width), each family's best band marked, and what its decoys reach (its null) as a dashed
    line of its colour."""
    fig, ax = figure(9.0, 3.4)
    centres = np.array([(lo + hi) / 2 for lo, hi in scan.bands_hz])
    widths = np.array([hi - lo for lo, hi in scan.bands_hz])
    size = 12 + 60 * widths / widths.max()
    # The families' own colours (FAMILY_COLOURS); the ball family read at BSF in a lighter green.
    colours = {"outer_race": FAMILY_COLOURS["bpfo"], "inner_race": FAMILY_COLOURS["bpfi"],
               "ball": FAMILY_COLOURS["two_bsf"], "ball_bsf": "#98df8a", "cage": FAMILY_COLOURS["ftf"]}
    for j, name in enumerate(scan.families):
        colour = colours.get(name, f"C{j}")
        ax.scatter(centres, scan.evidence_db[:, j], s=size, color=colour, alpha=0.55, label=name, lw=0)
        b = scan.best[j]
        ax.plot([b.band_hz[0], b.band_hz[1]], [b.evidence_db] * 2, color=colour, lw=2.5)
        ax.axhline(b.null_db, color=colour, ls="--", lw=0.8, alpha=0.7)
    ax.set_xlabel("band centre, Hz (bars: each family's best band)")
    ax.set_ylabel("family evidence, dB")
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    ax.set_title(title or "Band scan: where each defect family is strongest")
    fig.tight_layout()
    return fig, ax


def trend(times_s: np.ndarray, series: dict[str, np.ndarray], *, title: str = "Trend", ylabel: str = "",
          ylim: tuple[float, float] | None = None):
    fig, ax = figure(9.0, 2.8)
    for i, (name, v) in enumerate(series.items()):
        ax.plot(times_s, v, marker=".", ms=3, lw=0.8, label=name, color=f"C{i}")
    # Plain tick labels: an offset like "1e-10 + 9.99999999e-1" helps nobody read a confidence.
    ax.ticklabel_format(axis="y", useOffset=False)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_xlabel("time since start, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if series:
        ax.legend(loc="upper left", ncol=4)
    fig.tight_layout()
    return fig, ax


def alert_timeline(alerts: Iterable[dict], t0_ns: int, *, title: str = "Alert timeline",
                   span_s: tuple[float, float] | None = None):
    """One row per bearing; each alert a dot in its state's colour at its time; ``span_s`` is the time axis
    (the recording's span, so that one alert is seen in its context)."""
    alerts = list(alerts)
    bearings = sorted({a["bearing"] for a in alerts})
    fig, ax = figure(9.0, max(1.6, 0.5 * len(bearings) + 1.0))
    for a in alerts:
        y = bearings.index(a["bearing"])
        ax.plot([(a["time_ns"] - t0_ns) / 1e9], [y], "o", color=STATE_COLOURS.get(a["state"], "#616161"), ms=7)
        ax.text((a["time_ns"] - t0_ns) / 1e9, y + 0.18, f"{a['state']}: {a['fault']}", fontsize=7, ha="center")
    ax.set_yticks(range(len(bearings)))
    ax.set_yticklabels(bearings)
    ax.set_ylim(-0.6, len(bearings) - 0.3)
    if span_s is not None:
        ax.set_xlim(*span_s)
    ax.set_xlabel("time since start, s")
    ax.set_title(title if alerts else title + " (no alerts)")
    fig.tight_layout()
    return fig, ax


# --------------------------------------------------------------------------- response surfaces
# The paper's Fig. 15 (predicted vs actual) and Figs. 16-17 (the surface over each factor pair).

def surface_predicted_vs_actual(surface, path) -> Path:
    """Scatter of fitted against measured response, one point per run (labelled), and the y = x line."""
    y = np.asarray(surface.data[surface.response], dtype=float)
    yhat = surface.fitted_values
    fig = pyplot().figure(figsize=(5.5, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = float(min(y.min(), yhat.min())), float(max(y.max(), yhat.max()))
    pad = 0.05 * (hi - lo or 1.0)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="0.5", lw=1, label="predicted = actual")
    ax.scatter(y, yhat, color="tab:blue", zorder=3, label="runs")
    for i, (a, b) in enumerate(zip(y, yhat), start=1):
        ax.annotate(str(i), (a, b), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel(f"actual {surface.response}")
    ax.set_ylabel(f"predicted {surface.response}")
    r2 = f"R² = {surface.r2:.6g}" if surface.r2 is not None else ""
    ax.set_title(f"Predicted vs actual, {surface.response}  ({len(y)} runs{', ' + r2 if r2 else ''})", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    if surface.transform == "log10":
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    out = Path(path)
    to_png(fig, out)
    return out


def held_values(surface, hold: Mapping[str, float] | None = None) -> dict[str, float]:
    """Natural values at which factors not on a plot's axes are held: ``hold`` or each factor's centre."""
    hold = dict(hold or {})
    names = [f.name for f in surface.factors]
    unknown = [k for k in hold if k not in names]
    if unknown:
        raise InputError(f"--hold names unknown factor(s) {', '.join(unknown)} (factors: {', '.join(names)})")
    return {f.name: float(hold.get(f.name, f.centre)) for f in surface.factors}


def surface_pair(surface, x: str, y: str, path, hold: Mapping[str, float] | None = None,
                      n_grid: int = 31) -> Path:
    """Response surface over factors ``x`` and ``y`` (natural units, each over its low…high range), the
    other factors held; 3-D surface and a contour map with the fitted runs marked."""
    fm = surface.factor_map
    for name in (x, y):
        if name not in fm:
            raise InputError(f"unknown factor {name!r}")
    held = held_values(surface, hold)
    fx, fy = fm[x], fm[y]
    gx = np.linspace(min(fx.low, min(surface.data[x])), max(fx.high, max(surface.data[x])), n_grid)
    gy = np.linspace(min(fy.low, min(surface.data[y])), max(fy.high, max(surface.data[y])), n_grid)
    XX, YY = np.meshgrid(gx, gy)
    pts = {k: np.full(XX.size, v) for k, v in held.items()}
    pts[x], pts[y] = XX.ravel(), YY.ravel()
    ZZ = surface.predict_model_scale(pts).reshape(XX.shape)  # log10 surfaces are drawn on the log10 scale
    fig = pyplot().figure(figsize=(11.0, 4.6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot_surface(XX, YY, ZZ, cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
    ax3.set_xlabel(_axis_label(fx))
    ax3.set_ylabel(_axis_label(fy))
    ax3.set_zlabel(surface.model_response, labelpad=10)
    ax2 = fig.add_subplot(1, 2, 2)
    cs = ax2.contourf(XX, YY, ZZ, levels=15, cmap="viridis")
    fig.colorbar(cs, ax=ax2, label=surface.model_response)
    # Every fitted run projected on the plane (the held factors may differ from the runs' settings).
    ax2.scatter(surface.data[x], surface.data[y], s=40, color="white", edgecolor="black", zorder=3,
                clip_on=False, label="runs (projected)")
    ax2.set_xlabel(_axis_label(fx))
    ax2.set_ylabel(_axis_label(fy))
    ax2.legend(loc="upper right", fontsize=8)
    others = ", ".join(f"{k} = {v:g}" for k, v in held.items() if k not in (x, y))
    fig.subplots_adjust(left=0.04, right=0.95, wspace=0.25)
    fig.suptitle(f"{surface.response}: {x} × {y}" + (f"  (held: {others})" if others else ""), fontsize=10)
    out = Path(path)
    to_png(fig, out)
    return out


def _axis_label(f) -> str:
    label = f.label or f.name
    return f"{f.name}: {label}" + (f" [{f.units}]" if f.units else "") if label != f.name else (
        f.name + (f" [{f.units}]" if f.units else ""))


def surface_plots(surface, out_dir, hold: Mapping[str, float] | None = None, *, prefix: str | None = None) -> list[Path]:
    """Predicted vs actual and the surface of every factor pair into ``out_dir``; returns the PNG paths."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create plot directory {out}: {exc.strerror or exc}") from None
    stem = prefix or surface.response
    paths = [surface_predicted_vs_actual(surface, out / f"{stem}_predicted_vs_actual.png")]
    names = [f.name for f in surface.factors]
    for a, b in itertools.combinations(names, 2):
        paths.append(surface_pair(surface, a, b, out / f"{stem}_surface_{a}_{b}.png", hold))
    return paths


# --------------------------------------------------------------------------- the virtual rig
# The paper's Figs. 7-14: spectrum, Poincare map and orbit of a run (simulator.rig.Simulation with its
# simulator.dynamics report), and the step-size convergence study of docs/rig.md.

def rig_plots(sim, report, directory: Path, *, stem: str = "run",
             f_max_hz: float | None = None) -> list[Path]:
    """Write ``<stem>_spectrum.png``, ``<stem>_poincare.png``, ``<stem>_orbit.png``; return the paths."""
    plt = pyplot()
    directory = Path(directory)
    paths = []
    title = sim.label or f"{sim.rpm:g} rpm"
    f_max = f_max_hz or min(sim.fs / 2, max(10 * report.lines["BPFI"]["hz"], 1000.0))

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    sel = report.f <= f_max
    for ax, col, name in zip(axes, (0, 1), ("x (load direction)", "y")):
        ax.plot(report.f[sel], report.spectrum_g[sel, col], lw=0.7)
        for key, colour in (("VC", "C1"), ("BPFI", "C2"), ("2BSF", "C3")):
            ax.axvline(report.lines[key]["hz"], color=colour, lw=0.6, ls="--", label=key)
        ax.set_ylabel(f"{name}, g RMS")
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_title(f"{title}: spectrum of the rotor acceleration")
    axes[1].set_xlabel("frequency, Hz")
    fig.tight_layout()
    paths.append(directory / f"{stem}_spectrum.png")
    to_png(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(5, 5))
    pts = report.section
    ax.plot(pts[:, 0] * 1e6, pts[:, 1] * 1e3, ".", ms=3)
    ax.set_xlabel("x, µm")
    ax.set_ylabel("dx/dt, mm/s")
    ax.set_title(f"Poincaré map (once per cage turn)\n{report.motion.describe()}", fontsize=9)
    fig.tight_layout()
    paths.append(directory / f"{stem}_poincare.png")
    to_png(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(5, 5))
    n0 = int(0.2 * sim.displacement_m.shape[0])
    ax.plot(sim.displacement_m[n0:, 0] * 1e6, sim.displacement_m[n0:, 1] * 1e6, lw=0.3)
    ax.set_xlabel("x, µm")
    ax.set_ylabel("y, µm")
    ax.set_title(f"orbit of the rotor centre\n{title}", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    paths.append(directory / f"{stem}_orbit.png")
    to_png(fig, paths[-1])
    return paths


def convergence_plot(rows: list[dict], path: Path) -> Path:
    """Log-log error vs dt per case (rows: {"case", "dt", "error"}), with a dt² guide."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for case in dict.fromkeys(r["case"] for r in rows):
        sel = [r for r in rows if r["case"] == case]
        ax.loglog([r["dt"] for r in sel], [r["error"] for r in sel], "o-", label=case)
    dts = np.array(sorted({r["dt"] for r in rows}))
    ref = max(r["error"] for r in rows)
    ax.loglog(dts, ref * (dts / dts.max()) ** 2, "k--", lw=0.8, label="∝ dt²")
    ax.set_xlabel("dt, s")
    ax.set_ylabel("relative error")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    to_png(fig, path)
    return Path(path)


def trend_panels(panels: Sequence[tuple[str, dict[str, tuple[np.ndarray, np.ndarray]], str]], *,
                 xlabel: str = "time since the first window, s", width_in: float = 9.0,
                 panel_height_in: float = 2.0):
    """Stacked trend panels sharing the time axis: each ``(title, {name: (times, values)}, ylabel)``,
    times in the unit that ``xlabel`` names.

    For `bearing-monitor trend`: quantities of different units (overall RMS, family evidence in dB,
    probabilities) each get their own panel; every series keeps its own times (a quantity may be missing
    in some windows).
    """
    fig, axes = figure(width_in, max(2.0, panel_height_in * len(panels)), nrows=len(panels), ncols=1,
                       sharex=True, squeeze=False)
    for ax, (title, series, ylabel) in zip(axes[:, 0], panels):
        for i, (name, (t, v)) in enumerate(series.items()):
            colour = next((c for fam, c in FAMILY_COLOURS.items() if name.startswith(fam + "_")), f"C{i}")
            ax.plot(t, v, marker=".", ms=3, lw=0.8, label=name, color=colour)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        if series:
            ax.legend(loc="upper left", ncol=4)
    axes[-1, 0].set_xlabel(xlabel)
    fig.tight_layout()
    return fig, axes
