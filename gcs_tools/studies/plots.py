"""Figures of a comparison, answering the paper's Figs. 3-21 (headless, PNG)."""

from __future__ import annotations

import os

import numpy as np

AXES_POS = ("north", "east", "down")
AXES_ATT = ("roll", "pitch", "yaw")
AXES_DIST = ("u", "v", "w", "p", "q", "r")


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(plt, rows, title):
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.3 * rows), sharex=True)
    fig.suptitle(title)
    return fig, np.atleast_1d(axes)


def write_figures(flights: list, out_dir: str, title: str) -> list[str]:
    """One PNG per figure; returns their file names."""
    plt = pyplot()
    os.makedirs(out_dir, exist_ok=True)
    arrays = [(f.controller, f.arrays()) for f in flights]
    written = []

    def save(fig, name):
        fig.axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(name)

    # Position tracking error (Figs. 3, 9, 17).
    fig, ax = _grid(plt, 4, f"{title}: position error")
    for name, a in arrays:
        e = a["p"] - a["p_r"]
        for i in range(3):
            ax[i].plot(a["t"], e[:, i], label=name, lw=0.8)
        ax[3].semilogy(a["t"], np.maximum(np.linalg.norm(e, axis=1), 1e-3), lw=0.8)
    for i, n in enumerate(AXES_POS):
        ax[i].set_ylabel(f"{n} (m)")
    ax[3].set_ylabel("|e| (m)")
    ax[0].legend(fontsize=7, ncol=4)
    save(fig, "position_error.png")

    # Attitude and its command (Figs. 4, 10, 18).
    fig, ax = _grid(plt, 3, f"{title}: attitude (deg), dashed: command")
    for name, a in arrays:
        for i in range(3):
            line, = ax[i].plot(a["t"], np.degrees(np.unwrap(a["eta"][:, i])), lw=0.8,
                               label=name)
            ax[i].plot(a["t"], np.degrees(np.unwrap(a["eta_d"][:, i])), "--",
                       color=line.get_color(), lw=0.6)
    for i, n in enumerate(AXES_ATT):
        ax[i].set_ylabel(n)
    ax[0].legend(fontsize=7, ncol=4)
    save(fig, "attitude.png")

    def components(key, labels, title_, name, scale=1.0, truth=None):
        """One panel per component of ``key`` for every controller, truth in black."""
        fig, ax = _grid(plt, len(labels), f"{title}: {title_}")
        for ctrl, a in arrays:
            for i in range(len(labels)):
                ax[i].plot(a["t"], scale * a[key][:, i], lw=0.8, label=ctrl)
        for i, lab in enumerate(labels):
            if truth is not None:
                ax[i].plot(arrays[0][1]["t"], scale * arrays[0][1][truth][:, i], "k", lw=1.0)
            ax[i].set_ylabel(lab)
        ax[0].legend(fontsize=7, ncol=4)
        save(fig, name)

    # Figs. 5, 11, 20; 6-8, 13-15; 12, 19.
    components("w_b", "pqr", "body rates (deg/s)", "rates.png", scale=180.0 / np.pi)
    components("f_hat", AXES_DIST, "disturbance estimate, black: injected f",
               "disturbance_estimates.png", truth="f_true")
    components("v_b", "uvw", "body velocity (m/s)", "speeds.png")

    # Control inputs (Fig. 16).
    fig, ax = _grid(plt, 4, f"{title}: actuators")
    for name, a in arrays:
        c = a["cmd"]
        ax[0].plot(a["t"], c[:, 0] / 1e3, lw=0.8, label=name)
        ax[1].plot(a["t"], c[:, 1] / 1e3, lw=0.8)
        ax[2].plot(a["t"], np.degrees(c[:, 2]), lw=0.8)
        ax[3].plot(a["t"], np.degrees(c[:, 5]), lw=0.8)
    for i, n in enumerate(("T_p (kN)", "T_s (kN)", "tilt (deg)", "rudder (deg)")):
        ax[i].set_ylabel(n)
    ax[0].legend(fontsize=7, ncol=4)
    save(fig, "controls.png")

    components("v_w_hat", AXES_POS, "wind (m/s), black: truth", "wind.png",
               truth="v_w")  # Fig. 21
    return written
