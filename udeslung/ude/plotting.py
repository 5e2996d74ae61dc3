"""Matplotlib figures for training runs (arrays in, PNG out; no library state)."""

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_loss(history: list[dict], path: str) -> None:
    """Loss against iteration (log scale), one colour per phase / curriculum stage."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    it = np.array([h["iteration"] for h in history])
    loss = np.array([h["loss"] for h in history])
    keys = [(h["phase"], h["stage"], h["horizon_s"]) for h in history]
    for key in dict.fromkeys(keys):
        m = np.array([k == key for k in keys])
        label = "direct" if key[0] == "direct" else f"UDE, horizon {key[2]:.3g} s"
        ax.semilogy(it[m], loss[m], ".-", ms=2, lw=0.8, label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (normalised)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_rollout(t, true_load, pred_load, true_drones, pred_drones, path: str, title: str = "") -> None:
    """Positions (m, world) of load (T, 3) and drones (T, n, 3): data (dots) and
    UDE rollout (lines), x/y/z panels. Axis limits follow the data."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    n = true_drones.shape[1]
    for c, ax in enumerate(axes):
        ax.plot(t, true_load[:, c], "k.", ms=3, label="load (data)")
        ax.plot(t, pred_load[:, c], "k-", lw=1, label="load (UDE)")
        for i in range(n):
            col = f"C{i}"
            ax.plot(t, true_drones[:, i, c], ".", color=col, ms=3)
            ax.plot(t, pred_drones[:, i, c], "-", color=col, lw=1, label=f"drone {i}")
        ax.set_ylabel(f"{'xyz'[c]} (m)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=6, ncol=n + 2)
    axes[-1].set_xlabel("t (s)")
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
