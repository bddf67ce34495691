"""Figures of the pipeline, rendered off-screen to RGB arrays (the writer lives in io.py)."""

from __future__ import annotations

import numpy as np

from pipeline.common.figure import figure as _figure
from pipeline.common.figure import to_rgb as _to_rgb


def step_response_figure(title: str, t, xy, xy_ref, q_deg, q_ref_deg, tau, unit: str, torque_unit: str) -> np.ndarray:
    """Actual against desired x and y (the seed's figures 14-17), joint angles and torques."""
    return _to_rgb(step_response_plot(title, t, xy, xy_ref, q_deg, q_ref_deg, tau, unit, torque_unit))


#: where the step-response figure's axes go: fixed, and wide enough on every panel for the
#: widest tick labels matplotlib writes out before it turns to an offset or powers of ten (up to
#: eight characters: ``-750000``, ``-0.00025``, ``-0.12502``), so the figure needs no
#: ``tight_layout`` (a third of its time); the tests draw such labels on every panel
STEP_MARGINS = {"left": 0.105, "right": 0.985, "bottom": 0.08, "top": 0.925, "wspace": 0.3, "hspace": 0.1}


def step_response_plot(title: str, t, xy, xy_ref, q_deg, q_ref_deg, tau, unit: str, torque_unit: str):
    """The matplotlib ``Figure`` of :func:`step_response_figure`, not yet drawn."""
    fig = _figure(figsize=(10, 6.5), dpi=100)
    fig.subplots_adjust(**STEP_MARGINS)
    axes = fig.subplots(2, 2, sharex=True)
    for k, (ax, name) in enumerate(zip(axes[0], ("x", "y"))):
        ax.plot(t, xy[:, k], label=f"actual {name}")
        ax.axhline(xy_ref[k], color="k", ls="--", lw=1, label=f"desired {name}")
        ax.set_ylabel(f"{name} ({unit})")
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes[1, 0]
    for j in range(2):
        ax.plot(t, q_deg[:, j], label=f"theta{j + 1}")
        ax.axhline(q_ref_deg[j], color=f"C{j}", ls="--", lw=1)
    ax.set_ylabel("joint angle (deg)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    for j in range(2):
        ax.plot(t, tau[:, j], label=f"tau{j + 1}")
    ax.set_ylabel(f"motor torque ({torque_unit})")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    return fig


def message_figure(title: str, text: str) -> np.ndarray:
    """A figure that says why a scenario has no response (a refused target)."""
    fig = _figure(figsize=(10, 2), dpi=100)
    fig.text(0.02, 0.6, title, fontsize=14)
    fig.text(0.02, 0.45, text, fontsize=10, va="top", wrap=True)  # a long reason on several lines
    return _to_rgb(fig)
