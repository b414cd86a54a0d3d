"""Paper-style figures (Figs 3-9) from a run trace; matplotlib is an optional extra."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

PLOT_EXTRA_HINT = "plotting needs matplotlib: pip install 'usv-companion[plot]'"


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotUnavailable(PLOT_EXTRA_HINT) from None
    return plt


def require_matplotlib() -> None:
    _pyplot()


def _disturbance_panels(a: Any, b: Any, tr: dict[str, np.ndarray]) -> None:
    t = tr["t"]
    for k in ("X_wind", "Y_wind", "N_wind"):
        a.plot(t, tr[k], label=k, lw=0.8)
    a.set_title("Wind loads, body frame (Fig 3)")
    a.set_ylabel("N, N m")
    a.legend(fontsize=7)
    for k in ("X_wave", "Y_wave", "N_wave"):
        b.plot(t, tr[k], label=k, lw=0.8)
    b2 = b.twinx()
    b2.plot(t, tr["u_c"], "k--", lw=0.8, label="u_c")
    b2.plot(t, tr["v_c"], "k:", lw=0.8, label="v_c")
    b2.set_ylabel("current m/s")
    b.set_title("Wave loads and current (Fig 3)")
    b.legend(fontsize=7, loc="upper left")
    b2.legend(fontsize=7, loc="upper right")


def _error_panels(a: Any, b: Any, traces: dict[str, dict[str, np.ndarray]]) -> None:
    for label, tr in traces.items():
        a.plot(tr["t"], tr["e_u"], lw=0.6, label=f"e_u ({label})")
        b.plot(tr["t"], tr["e_psi"], lw=0.6, label=f"e_psi ({label})")
    a.set_title("Surge speed error")
    b.set_title("Heading error")
    a.legend(fontsize=7)
    b.legend(fontsize=7)


def plot_traces(traces: dict[str, dict[str, np.ndarray]], path: str | Path, title: str) -> None:
    """One PNG with disturbances, surge, yaw, gains, thrusts and the XY path.

    `traces` maps a label (e.g. the controller name) to its trace.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(4, 2, figsize=(13, 14))
    first = next(iter(traces.values()))
    t = first["t"]
    if "X_wind" in first:
        _disturbance_panels(axes[0, 0], axes[0, 1], first)
    else:  # a flight log has no disturbance truth: show the tracking errors instead
        _error_panels(axes[0, 0], axes[0, 1], traces)
    ax = axes[1, 0]
    ax.plot(t, first["u_d"], "k--", lw=1, label="u_d")
    for label, tr in traces.items():
        ax.plot(tr["t"], tr["u"], lw=0.8, label=f"u ({label})")
    ax.set_title("Surge speed (Figs 4, 8)")
    ax.set_ylabel("m/s")
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    ax.plot(t, first["psi_d"], "k--", lw=1, label="psi_d")
    for label, tr in traces.items():
        ax.plot(tr["t"], tr["psi"], lw=0.8, label=f"psi ({label})")
    ax.set_title("Heading (Figs 4, 8)")
    ax.set_ylabel("rad")
    ax.legend(fontsize=7)
    ax = axes[2, 0]
    for label, tr in traces.items():
        ax.plot(tr["t"], tr["K1_u"], lw=0.8, label=f"K1_u ({label})")
        ax.plot(tr["t"], tr["K1_psi"], lw=0.8, label=f"K1_psi ({label})")
    ax.set_title("Adaptive gains (Figs 5, 9)")
    ax.legend(fontsize=7)
    ax = axes[2, 1]
    for label, tr in traces.items():
        ax.plot(tr["t"], tr["s_u"], lw=0.6, label=f"s_u ({label})")
        ax.plot(tr["t"], tr["s_psi"], lw=0.6, label=f"s_psi ({label})")
    ax.set_title("Sliding variables")
    ax.legend(fontsize=7)
    ax = axes[3, 0]
    for label, tr in traces.items():
        ax.plot(tr["t"], tr["T_port"], lw=0.5, label=f"T_port ({label})")
        ax.plot(tr["t"], tr["T_stbd"], lw=0.5, label=f"T_stbd ({label})")
    ax.set_title("Thruster commands (Figs 6, 9)")
    ax.set_ylabel("N")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    ax = axes[3, 1]
    if np.isfinite(first["x_d"]).any():
        ax.plot(first["y_d"], first["x_d"], "k--", lw=1, label="desired")
    for label, tr in traces.items():
        ax.plot(tr["y"], tr["x"], lw=0.9, label=label)
    ax.set_title("Path, NED (Fig 7): east right, north up")
    ax.set_xlabel("y east [m]")
    ax.set_ylabel("x north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    for a in axes.flat[:-1]:
        a.grid(alpha=0.3)
    axes[3, 1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
