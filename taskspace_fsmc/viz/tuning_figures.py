"""Figures of tuning runs: best cost against evaluations, and the two SAMBA probabilities."""

from __future__ import annotations

from taskspace_fsmc.viz.figures import new_figure, styled


def convergence_figure(runs: dict, title: str = "SAMBA tuning convergence",
                       relative: bool = False):
    """``runs``: label -> list of IterationRecord (nfev, best_cost, pr1, pr2).

    ``relative`` divides each run's best cost by its first iteration's, so runs with costs of
    different units or sizes share one axis.
    """
    with styled():
        fig, (ax, axp) = new_figure(2, 1, sharex=True, figsize=(7.0, 5.2),
                                      gridspec_kw={"height_ratios": [2, 1]})
        for c, (label, records) in enumerate(runs.items()):
            nfev = [r.nfev for r in records]
            costs = [r.best_cost for r in records]
            scale = costs[0] if relative and costs and costs[0] > 0 else 1.0
            ax.plot(nfev, [v / scale for v in costs], color=f"C{c}", label=label)
            axp.plot(nfev, [r.pr1 for r in records], color=f"C{c}", label=f"Pr1 {label}")
            axp.plot(nfev, [r.pr2 for r in records], color=f"C{c}", ls="--",
                     label=f"Pr2 {label}")
        ax.set_yscale("log")
        ax.set_ylabel("best cost / first iteration's" if relative else "best cost (m for MRSE)")
        ax.set_title(title)
        ax.legend()
        axp.set_ylabel("modification\nprobability")
        axp.set_xlabel("evaluations (rollouts)")
        axp.set_ylim(0, 1)
        axp.legend(ncol=2, fontsize=8)
        fig.tight_layout()
    return fig
