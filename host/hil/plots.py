"""The HIL run's plots: link errors over CAN against the in-process loop."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from host.hil.session import HilRun  # noqa: E402
from host.loop.closed_loop import RunResult  # noqa: E402


def plot_hil_vs_inprocess(hil: dict[str, HilRun], inproc: dict[str, RunResult], out: Path) -> Path:
    nj = max(r.result.link_error_deg.shape[1] for r in hil.values())
    fig, axes = plt.subplots(len(hil), nj, figsize=(max(11.0, 3.7 * nj), 2.8 * len(hil)), squeeze=False)
    for i, (c, run) in enumerate(hil.items()):
        for j in range(nj):
            ax = axes[i, j]
            ax.plot(inproc[c].t_s, inproc[c].link_error_deg[:, j], lw=2.5, alpha=0.5, label="in-process (cffi)")
            ax.plot(run.result.t_s, run.result.link_error_deg[:, j], lw=0.9, label="HIL over CAN")
            ax.set_title(f"{c}, joint {j + 1}", fontsize=9)
            ax.set_ylabel("q_r - q (deg)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for j in range(nj):
            axes[i, j].set_xlabel("t (s)")
    fig.tight_layout()
    path = out / "hil_vs_in_process.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
