"""The bench's figures beside its tables (``mavp.eval.tables``): q5's feedback ablation and q8's
estimate drift over a session."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_feedback_ablation(cells: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    names = list(cells)
    rates = [100 * cells[n]["success_rate"] for n in names]
    err = [[100 * (cells[n]["success_rate"] - cells[n]["success_ci95"][0]) for n in names],
           [100 * (cells[n]["success_ci95"][1] - cells[n]["success_rate"]) for n in names]]
    axes[0].bar(names, rates, yerr=err, color=["tab:gray", "tab:blue"], capsize=4)
    axes[0].set_ylabel("success (%)")
    panels = ((axes[1], "position_rmse_cm", "position RMSE (cm)"), (axes[2], "yaw_rmse_deg", "yaw RMSE (deg)"))
    for ax, key, unit in panels:
        ax.bar(names, [cells[n][key] or 0.0 for n in names], color=["tab:gray", "tab:blue"])
        ax.set_ylabel(unit)
    fig.suptitle("Q5: feedback ablation, conveyor_picking")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_session_drift(cells: dict, path: Path) -> bool:
    """Per task: the median estimate error (simulation only) and the success of each trial
    position in the session, initial vs ongoing; False when there is nothing to draw."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in cells if any((cells[t][m].get("sessions") or {}).get("success_by_trial") for m in cells[t])]
    if not tasks:
        return False
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.6 * len(tasks), 5.6), squeeze=False, sharex=True)
    for k, t in enumerate(tasks):
        for mode, colour in (("initial", "tab:red"), ("ongoing", "tab:blue")):
            sess = cells[t][mode].get("sessions") or {}
            err = [np.nan if e is None else e for e in sess.get("estimate_error_cm_p50_by_trial", [])]
            succ = sess.get("success_by_trial", [])
            axes[0, k].plot(range(1, len(err) + 1), err, "o-", color=colour, label=mode)
            axes[1, k].plot(range(1, len(succ) + 1), [100 * x for x in succ], "o-", color=colour, label=mode)
        axes[0, k].set_title(t, fontsize=10)
        axes[0, k].set_ylabel("estimate error, median (cm)")
        axes[1, k].set_ylabel("success (%)")
        axes[1, k].set_xlabel("trial in the session")
        axes[1, k].set_ylim(-5, 105)
        n = max(len((cells[t][m].get("sessions") or {}).get("success_by_trial", [])) for m in cells[t])
        axes[1, k].set_xticks(range(1, n + 1))
        for ax in axes[:, k]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("initial alignment only vs ongoing map localisation", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
