"""The bench's figures beside its tables (``mavp.eval.tables``): q5's feedback ablation, q7's
policy families against the paper, and q8's estimate drift over a session."""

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
    # clipped at 0: a Wilson bound at 0 or 1 can sit a rounding error inside the rate
    err = [[max(0.0, 100 * (cells[n]["success_rate"] - cells[n]["success_ci95"][0])) for n in names],
           [max(0.0, 100 * (cells[n]["success_ci95"][1] - cells[n]["success_rate"])) for n in names]]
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


def plot_policy_families(cells: dict, path: Path, title: str = "") -> bool:
    """q7 (Table V) as bars: one panel per policy family (stacked), for each task the success of
    velocity (V) and map-pose-aug (P) with their 95% intervals, the paper's value as a red tick.
    ``cells``: {task: {family: {variant: cell}}} (``tables.table_q7``); False when empty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(cells)
    families = list(dict.fromkeys(f for t in tasks for f in cells[t]))
    if not tasks or not families:
        return False
    variants = (("velocity", "V", "tab:gray"), ("map-pose-aug", "P", "tab:blue"))
    fig, axes = plt.subplots(len(families), 1, figsize=(2.0 + 1.5 * len(tasks), 0.6 + 2.4 * len(families)),
                             squeeze=False, sharex=True)
    x = np.arange(len(tasks))
    for ax, fam in zip(axes[:, 0], families, strict=True):
        for k, (variant, short, colour) in enumerate(variants):
            c = [cells[t].get(fam, {}).get(variant) for t in tasks]
            rate = np.array([np.nan if v is None else 100 * v["success_rate"] for v in c])
            lo = np.array([np.nan if v is None else 100 * v["success_ci95"][0] for v in c])
            hi = np.array([np.nan if v is None else 100 * v["success_ci95"][1] for v in c])
            pos = x + (k - 0.5) * 0.38
            ax.bar(pos, np.nan_to_num(rate), width=0.36, color=colour, label=short,
                   yerr=[np.clip(np.nan_to_num(rate - lo), 0, None), np.clip(np.nan_to_num(hi - rate), 0, None)],
                   capsize=2,
                   error_kw={"lw": 0.8, "ecolor": "0.35"})
            paper = [np.nan if v is None or v.get("paper_value") is None else v["paper_value"] for v in c]
            ax.scatter(pos, paper, marker="_", s=220, linewidths=2.2, color="tab:red", zorder=3,
                       label="paper" if k == len(variants) - 1 else None)
        ax.set_ylabel(f"{fam.upper()}: success (%)", fontsize=9)
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[-1, 0].set_xticks(x, [t.replace("_", " ") for t in tasks], fontsize=8)
    axes[0, 0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(title or "Q7: policy families, velocity (V) vs map-pose-aug (P)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
