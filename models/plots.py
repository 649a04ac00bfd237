"""PNG plots of a fitted response surface: predicted vs actual (the paper's Fig. 15) and the response
surface over each pair of factors with the others held (Figs. 16–17).

matplotlib is imported inside the functions and drawn through the Agg canvas directly (no pyplot, no
global backend switch), so importing this module costs nothing and it works on a headless gateway.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Mapping

import numpy as np

from simulator.errors import InputError


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def plot_predicted_vs_actual(surface, path) -> Path:
    """Scatter of fitted against measured response, one point per run (labelled), and the y = x line."""
    y = np.asarray(surface.data[surface.response], dtype=float)
    yhat = surface.fitted_values
    fig = _figure(5.5, 5.0)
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
    fig.savefig(out)
    return out


def held_values(surface, hold: Mapping[str, float] | None = None) -> dict[str, float]:
    """Natural values at which factors not on a plot's axes are held: ``hold`` or each factor's centre."""
    hold = dict(hold or {})
    names = [f.name for f in surface.factors]
    unknown = [k for k in hold if k not in names]
    if unknown:
        raise InputError(f"--hold names unknown factor(s) {', '.join(unknown)} (factors: {', '.join(names)})")
    return {f.name: float(hold.get(f.name, f.centre)) for f in surface.factors}


def plot_surface_pair(surface, x: str, y: str, path, hold: Mapping[str, float] | None = None,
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
    fig = _figure(11.0, 4.6)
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
    fig.savefig(out)
    return out


def _axis_label(f) -> str:
    label = f.label or f.name
    return f"{f.name}: {label}" + (f" [{f.units}]" if f.units else "") if label != f.name else (
        f.name + (f" [{f.units}]" if f.units else ""))


def plot_all(surface, out_dir, hold: Mapping[str, float] | None = None, *, prefix: str | None = None) -> list[Path]:
    """Predicted vs actual and the surface of every factor pair into ``out_dir``; returns the PNG paths."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create plot directory {out}: {exc.strerror or exc}") from None
    stem = prefix or surface.response
    paths = [plot_predicted_vs_actual(surface, out / f"{stem}_predicted_vs_actual.png")]
    names = [f.name for f in surface.factors]
    for a, b in itertools.combinations(names, 2):
        paths.append(plot_surface_pair(surface, a, b, out / f"{stem}_surface_{a}_{b}.png", hold))
    return paths
