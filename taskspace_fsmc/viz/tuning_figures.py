"""Figures of tuning runs: best cost against evaluations, and the two SAMBA probabilities."""

from __future__ import annotations

from matplotlib.ticker import (
    FuncFormatter,
    LogFormatterSciNotation,
    LogLocator,
    MaxNLocator,
    NullFormatter,
)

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
            ax.plot(nfev, [v / scale for v in costs], color=f"C{c}", label=label,
                    drawstyle="steps-post")
            axp.plot(nfev, [r.pr1 for r in records], color=f"C{c}", label=f"Pr1 {label}")
            axp.plot(nfev, [r.pr2 for r in records], color=f"C{c}", ls="--",
                     label=f"Pr2 {label}")
        ax.set_yscale("log")
        # labelled ticks at 1, 2 and 5 times each power of ten, so a run that improves by
        # less than a decade still has several; the x axis starts at zero evaluations
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
        ax.yaxis.set_minor_formatter(LogFormatterSciNotation(labelOnlyBase=False,
                                                             minor_thresholds=(2, 0.5)))
        axp.set_xlim(left=0)
        axp.xaxis.set_major_locator(MaxNLocator(nbins=6, integer=True))
        ax.set_ylabel("best cost / first iteration's" if relative else "best cost (m for MRSE)")
        ax.set_title(title)
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
        axp.set_ylabel("modification\nprobability")
        axp.set_xlabel("evaluations (rollouts)")
        axp.set_ylim(0, 1)
        axp.legend(ncol=2, fontsize=8)
        fig.tight_layout()
    return fig


#: how the marked gains are drawn on a Pareto front: marker, colour
_MARK_STYLES = (("*", "black"), ("D", "tab:red"), ("P", "tab:blue"), ("X", "tab:green"))


def pareto_figure(result, title: str = "Pareto front: tracking error, effort, chattering"):
    """MRSE against RMS torque of every evaluated point, coloured by the chattering index.

    ``result``: a :class:`~taskspace_fsmc.tuning.pareto.ParetoResult`. Dominated points are
    faint, the non-dominated ones opaque and outlined; the marks (e.g. Table II and III, or
    the start gains) and the default cost's choice are labelled.
    """
    import matplotlib.colors as mcolors
    import numpy as np

    F = result.objectives()
    on_front = np.zeros(len(F), dtype=bool)
    on_front[result.front] = True
    marks = {name: p.objectives for name, p in result.marks.items()}
    if result.default_choice is not None:
        marks["default cost's choice"] = tuple(F[result.default_choice])
    chatter = np.concatenate([F[:, 2], [m[2] for m in marks.values()]])
    positive = chatter[chatter > 0]
    low = float(positive.min()) if positive.size else 1e-6
    high = max(float(chatter.max()) if chatter.size else 1.0, low * 10)
    norm = mcolors.LogNorm(vmin=low, vmax=high)
    with styled():
        fig, ax = new_figure(figsize=(7.0, 5.0))
        ax.scatter(F[~on_front, 0] * 1e3, F[~on_front, 1], c=np.maximum(F[~on_front, 2], low),
                   norm=norm, cmap="viridis", s=10, alpha=0.15, linewidths=0,
                   label=f"dominated ({int((~on_front).sum())})")
        dots = ax.scatter(F[on_front, 0] * 1e3, F[on_front, 1],
                          c=np.maximum(F[on_front, 2], low), norm=norm, cmap="viridis", s=28,
                          edgecolors="black", linewidths=0.6,
                          label=f"non-dominated ({int(on_front.sum())})")
        for (name, (mrse, rms, chat)), (marker, colour) in zip(
                marks.items(), _MARK_STYLES * (1 + len(marks) // len(_MARK_STYLES)),
                strict=False):
            ax.scatter([mrse * 1e3], [rms], marker=marker, s=140, c=[max(chat, low)],
                       norm=norm, cmap="viridis", edgecolors=colour, linewidths=1.8,
                       label=f"{name} (chattering {chat:.3g} N m)", zorder=5)
        ax.set_xscale("log")
        # ticks at 1, 2 and 5 per decade as plain numbers: the default labels every minor tick
        # in scientific notation, which overlap on a front spanning one decade
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        # the torque axis spans the front and the marks: a far dominated point would
        # squeeze them into a line; how many are left out is said in the legend's title
        shown = np.concatenate([F[on_front, 1], [m[1] for m in marks.values()]])
        hidden = 0
        if shown.size:
            low_t, high_t = float(shown.min()), float(shown.max())
            pad = 0.1 * (high_t - low_t) or 0.05 * abs(high_t) or 1.0
            ax.set_ylim(min(low_t, float(F[:, 1].min())) - pad, high_t + pad)
            hidden = int(np.sum(F[:, 1] > high_t + pad))
        ax.set_xlabel("MRSE (mm)")
        ax.set_ylabel("RMS torque, mean over the joints (N m)")
        ax.set_title(title)
        fig.colorbar(dots, ax=ax, label="chattering index, mean over the joints (N m)")
        ax.legend(fontsize=7, loc="best", framealpha=0.9,
                  title=(f"{hidden} dominated point{'s' if hidden > 1 else ''} above the axis"
                         if hidden else None),
                  title_fontsize=7)
        fig.tight_layout()
    return fig
