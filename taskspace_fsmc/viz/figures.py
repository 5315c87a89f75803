"""Matplotlib figures of simulation results, in one style, with units on every axis.

Figures are :class:`matplotlib.figure.Figure` objects drawn on their own canvas: nothing here
touches pyplot's global state or the user's backend, so the package works inside a notebook
or a GUI application as it does headless.

Conventions, the same in every figure:

- task axes are named by the world axis they measure: "world x", "world y", "world z" and,
  for orientation rows, "rot x", "rot y", "rot z" (rotation about the world axis);
- tracking errors are in millimetres (mm) and milliradians (mrad), sliding variables in mm/s
  and mrad/s; ticks never carry an offset or a "1e-5" multiplier;
- joints are named as in the URDF, and torque plots draw the effort limits and joint plots
  the position stops that the plant enforced (``SimulationResult.joint_limits``, a
  :class:`~taskspace_fsmc.limits.JointLimits`; for a result without them, those of the
  model the figure is given), else "joint 1", "joint 2", ... and no limits; a limit far
  outside the data is written in the panel instead of squashing the curve;
- :data:`CAPTIONS` says, per figure, what to look at;
- curves against time (and the spectrum against frequency) are drawn through their min/max
  envelope per pixel column (:mod:`taskspace_fsmc.viz.decimate`): the same picture as every
  sample, so a 60 s run draws about as fast as a 6 s one;
- the run figures are laid out by :func:`taskspace_fsmc.viz.layout.fit_margins` from what
  they show, without a layout pass that draws them, and drawn once when saved; log axes are
  labelled 10⁻³ in plain Unicode (:class:`taskspace_fsmc.viz.layout.PowerOfTen`).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import PIL.Image
from matplotlib import transforms
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator, ScalarFormatter

from taskspace_fsmc.io import atomic_write_bytes, atomic_write_text
from taskspace_fsmc.simulation import SimulationResult
from taskspace_fsmc.viz.decimate import decimated, pixel_columns
from taskspace_fsmc.viz.layout import (
    InView,
    fit_margins,
    legend_height_pt,
    log_ticks,
    room_below_pt,
    unlabelled_ticks,
)

STYLE: dict[str, Any] = {
    "figure.figsize": (7.0, 4.2),
    "figure.dpi": 110,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "lines.linewidth": 1.2,
    "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-4, 5),
}
#: the name of each task axis in every label (the paper's X, Y are world x, z)
AXIS_LABEL = {"x": "world x", "y": "world y", "z": "world z", "rx": "rot x", "ry": "rot y",
              "rz": "rot z"}
LIMIT_STYLE = {"color": "C3", "ls": "--", "lw": 1.0}

#: what each figure of a run shows and what to look at (the report and figures.md use them)
CAPTIONS = {
    "trajectory": "Desired (dashed) and actual (solid) end-effector path in the two world "
                  "axes the reference moves along most. The inset magnifies the end of the "
                  "run (+ desired, x actual), in a box ten times the final error wide.",
    "errors": "Tracking error per task axis (mm, or mrad on orientation axes), over the whole "
              "run (left) and after the settling window (right, its own scale): the residual "
              "error the controller leaves.",
    "error_norm": "Norm of the position error |e| (mm, log scale) against time; the dotted "
                  "line marks the end of the settling window. A straight fall is exponential "
                  "convergence; a floor is the residual error.",
    "torques": "Joint torques (N m) with the URDF's effort limits (red dashed, or written in "
               "the panel when far off scale). Fast switching between two levels is "
               "chattering.",
    "joints": "Joint positions (rad) with the URDF's position limits (red dashed, or written "
              "in the panel when far off scale).",
    "torque_spectrum": "Amplitude spectrum of each joint torque after the settling window "
                       "(log scale). A smooth law has its energy at the reference's "
                       "frequency; chattering shows as a broad hump or peaks at high "
                       "frequency (marked).",
    "sliding": "Sliding variable s = e' + lambda e per task axis (mm/s or mrad/s): it should "
               "reach and stay near zero; its width after settling is the boundary layer.",
    "phase": "Sliding phase portrait: s against ds/dt per task axis, from the start (circle) "
             "to the end (square). The state reaches s = 0 and stays in a band about it; "
             "sliding-mode chattering draws a thick vertical smear there.",
    "disturbance": "External disturbance T_d applied to the task axes (N, or N m on "
                   "orientation axes).",
    "stability": "Stability conditions along the run. Left, eq (32): the uncertainty "
                 "|Delta f_i| (N) must stay under the switching gain K_i (dashed). Right, eq "
                 "(33): |dD_x,ii/dt| / 2 must stay under A_ii (dashed). A curve above its "
                 "line is where the proof's condition fails.",
}


def axis_label(axis: str) -> str:
    """'world x' for x, 'rot z' for rz (see :data:`AXIS_LABEL`)."""
    return AXIS_LABEL.get(axis, axis)


def unit(axis: str, linear: str, angular: str) -> str:
    """The unit of a task axis: ``linear`` for x, y, z, ``angular`` for rx, ry, rz."""
    return angular if axis.startswith("r") else linear


def styled():
    """A context in which artists take :data:`STYLE`."""
    return matplotlib.rc_context(STYLE)  # type: ignore[arg-type]  # a plain dict of rcParams


def new_figure(nrows: int = 1, ncols: int = 1, **subplots: Any) -> tuple[Figure, Any]:
    """A Figure in :data:`STYLE` and its axes (as ``plt.subplots`` returns them)."""
    figsize = subplots.pop("figsize", STYLE["figure.figsize"])
    fig = Figure(figsize=figsize, dpi=STYLE["figure.dpi"])
    return fig, fig.subplots(nrows, ncols, **subplots)


def save(fig: Figure, path: Path, crop: bool = True) -> Path:
    """Write ``fig`` as a PNG at ``path``, atomically.

    ``crop``: trim the page to what is drawn (a second layout pass); a figure already laid
    out to fill its page (the run figures, :func:`fit_margins`) is drawn once and written as
    it is.
    """
    buf = io.BytesIO()
    if crop:
        fig.savefig(buf, format="png", bbox_inches="tight")
    else:
        canvas = FigureCanvasAgg(fig)  # its own canvas: no backend is chosen or changed
        # unhinted glyphs: FreeType's TrueType hinting interpreter was a tenth of a run
        # figure's instructions, for antialiasing differences only (fit_margins' widths
        # are the font's own unhinted advances, rounded up)
        with matplotlib.rc_context({"text.hinting": "no_hinting"}):
            canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        image = PIL.Image.fromarray(rgba)  # (h, w, 4) uint8: RGBA
        # an opaque page loses nothing as RGB, and encodes in a third of the time; zlib
        # level 1: 60 % of level 3's time for a PNG 5 % larger
        if bool(np.all(rgba[..., 3] == 255)):
            image = image.convert("RGB")
        image.save(buf, format="png", compress_level=1)
    return atomic_write_bytes(path, buf.getvalue())


def plain_ticks(ax, nbins: int = 5) -> None:
    """At most ``nbins`` ticks per axis, plain numbers: no offset, no 1e-5 multiplier."""
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() != "linear":
            continue
        axis.set_major_locator(InView(MaxNLocator(nbins=nbins)))
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        axis.set_major_formatter(formatter)


def _run_limits(result: SimulationResult, model=None):
    """The joints' names and limits of a run: the plant's (``result.joint_limits``, what the
    plant enforced, also in a run read back from its folder), else ``model``'s, else None."""
    limits = getattr(result, "joint_limits", None)  # a stand-in result may have none
    if limits is not None:
        return limits
    if model is None:
        return None
    from taskspace_fsmc.limits import JointLimits

    return JointLimits.from_model(model.model)


def _joint_labels(n: int, limits=None) -> list[str]:
    """The URDF's joint names (``limits``: a JointLimits) if there are n of them."""
    names = list(limits.names) if limits is not None else []
    return names if len(names) == n else [f"joint {j + 1}" for j in range(n)]


def _draw_limits(ax, values: np.ndarray, low: float | None, high: float | None,
                 unit_text: str, what: str) -> None:
    """Dashed lines at the limits if they are near the data, else a note in the panel."""
    finite = [v for v in (low, high) if v is not None and np.isfinite(v)]
    if not finite:
        return
    span = max(float(np.ptp(values)), 1e-9)
    lo, hi = float(np.min(values)), float(np.max(values))
    drawn: list[float] = []
    off: list[float] = []
    for v in finite:
        (drawn if lo - 2 * span <= v <= hi + 2 * span else off).append(v)
    for k, v in enumerate(drawn):
        ax.axhline(v, **LIMIT_STYLE, label=f"{what} limit" if k == 0 else None)
    if off:
        if len(off) == 2 and np.isclose(off[0], -off[1]):
            text = f"±{abs(off[0]):g}"
        else:
            text = ", ".join(f"{v:g}" for v in off)
        ax.set_title(f"{what} limit {text} {unit_text} (off scale)", fontsize=7, color="C3",
                     loc="right", pad=2, y=1.0)


def per_axis_figure(t, values, labels, ylabel, title, zoom_after: float | None = None,
                    limits: list[tuple[float | None, float | None]] | None = None,
                    limit_name: str = "", limit_unit: str = ""):
    """One panel per column; with ``zoom_after`` a second column zooms on t >= zoom_after.

    ``ylabel`` is one unit for all panels or a list with one per panel; ``limits`` one
    (low, high) per panel, drawn with :func:`_draw_limits`.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[1]
    with styled():
        cols = 2 if zoom_after is not None else 1
        fig, axes = new_figure(n, cols, sharex="col", squeeze=False,
                               figsize=(9.0 if cols == 2 else 7.0, 1.9 * n + 0.9))
        columns = pixel_columns(fig)
        for r in range(n):
            unit_r = ylabel[r] if isinstance(ylabel, list) else ylabel
            axes[r, 0].plot(*decimated(t, values[:, r], columns), color=f"C{r % 10}")
            axes[r, 0].set_ylabel(f"{labels[r]}\n{unit_r}")
            if limits is not None:
                _draw_limits(axes[r, 0], values[:, r], *limits[r], limit_unit, limit_name)
            if zoom_after is not None:
                mask = t >= zoom_after
                axes[r, 1].plot(*decimated(t[mask], values[mask, r], columns),
                                color=f"C{r % 10}")
                axes[r, 1].set_ylabel(unit_r)
                if r == 0:
                    axes[r, 1].set_title(f"after the settling window, t >= {zoom_after:g} s",
                                         fontsize=9, y=1.0)
        for ax in axes.flat:
            plain_ticks(ax, 4 if n > 3 else 5)
        for c in range(cols):
            axes[-1, c].set_xlabel("time (s)")
        fig.suptitle(title)
        if limits is not None and any(ax.get_legend_handles_labels()[1] for ax in axes.flat):
            handles, names = next(ax.get_legend_handles_labels() for ax in axes.flat
                                  if ax.get_legend_handles_labels()[1])
            fig.legend(handles[:1], names[:1], loc="upper right", fontsize=8, frameon=False)
        fit_margins(fig)
        unlabelled_ticks(fig)
    return fig


def _error_scale(axis: str) -> tuple[float, str]:
    return (1e3, "(mrad)") if axis.startswith("r") else (1e3, "(mm)")


def trajectory_figure(result: SimulationResult, title: str):
    """Desired and actual path in the two position axes the reference spans most (m), with an
    inset magnifying the end of the run."""
    with styled():
        fig, ax = new_figure(figsize=(5.6, 5.2))
        lin = [k for k, a in enumerate(result.axes) if not a.startswith("r")] or [0]
        spread = np.ptp(result.x_d[:, lin], axis=0)
        i, j = sorted(np.array(lin)[np.argsort(-spread, kind="stable")[:2]].tolist()
                      if len(lin) >= 2 else [lin[0], lin[0]])
        ax.plot(result.x_d[:, i], result.x_d[:, j], "k--", lw=1.0, label="desired")
        ax.plot(result.x[:, i], result.x[:, j], "C0", label="actual", alpha=0.85)
        ax.plot(result.x[0, i], result.x[0, j], "o", color="C3", label="start")
        ax.set_xlabel(f"{axis_label(result.axes[i])} {unit(result.axes[i], '(m)', '(rad)')}")
        ax.set_ylabel(f"{axis_label(result.axes[j])} {unit(result.axes[j], '(m)', '(rad)')}")
        ax.set_aspect("equal", adjustable="datalim")
        plain_ticks(ax, 5)
        ax.set_title(title, y=1.0)
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
        # the inset: around the end of the run, a box ten times the final error wide
        gap = float(np.hypot(result.x[-1, i] - result.x_d[-1, i],
                             result.x[-1, j] - result.x_d[-1, j]))
        if i != j and len(result.t) > 2:
            half = max(5 * gap, 1e-5)
            cx = (result.x[-1, i] + result.x_d[-1, i]) / 2
            cy = (result.x[-1, j] + result.x_d[-1, j]) / 2
            inset = ax.inset_axes((1.05, 0.05, 0.5, 0.5))
            inset.plot(result.x_d[:, i], result.x_d[:, j], "k--", lw=1.0)
            inset.plot(result.x[:, i], result.x[:, j], "C0")
            inset.plot(result.x_d[-1, i], result.x_d[-1, j], "k+", ms=7)
            inset.plot(result.x[-1, i], result.x[-1, j], "x", color="C0", ms=6)
            inset.set_xlim(cx - half, cx + half)
            inset.set_ylim(cy - half, cy + half)
            inset.set_xticks([])
            inset.set_yticks([])
            inset.set_title(f"at t = {result.t[-1]:g} s: box {2 * half * 1e3:.2g} mm,\n"
                            f"error {gap * 1e3:.2g} mm", fontsize=7, y=1.0)
        # right of the axes: the legend, then the inset (from 1.05 to 1.55 axes widths)
        fit_margins(fig, right_fraction=0.6)
    return fig


def error_figure(result: SimulationResult, title: str, settle: float):
    """Tracking error per axis in mm (mrad), whole run and after ``settle`` seconds."""
    labels = [f"e {axis_label(a)}" for a in result.axes]
    scales = np.array([_error_scale(a)[0] for a in result.axes])
    units = [_error_scale(a)[1] for a in result.axes]
    return per_axis_figure(result.t, result.e * scales, labels, units, title, zoom_after=settle)


def error_norm_figure(result: SimulationResult, title: str, settle: float | None = None,
                      tolerance_m: float | None = None):
    """|e| of the position rows in mm (and of the orientation rows in mrad), log scale."""
    pos = [k for k, a in enumerate(result.axes) if not a.startswith("r")]
    rot = [k for k, a in enumerate(result.axes) if a.startswith("r")]
    floor = 1e-6
    with styled():
        fig, ax = new_figure(figsize=(7.0, 3.6))
        columns = pixel_columns(fig)
        if pos:
            norm = np.linalg.norm(result.e[:, pos], axis=1) * 1e3
            names = ", ".join(axis_label(result.axes[k]) for k in pos)
            ax.semilogy(*decimated(result.t, np.maximum(norm, floor), columns), color="C0",
                        label=f"|e| position ({names}) (mm)")
        if rot:
            norm_r = np.linalg.norm(result.e[:, rot], axis=1) * 1e3
            ax.semilogy(*decimated(result.t, np.maximum(norm_r, floor), columns), color="C1",
                        label="|e| orientation (mrad)")
        if tolerance_m is not None:
            ax.axhline(tolerance_m * 1e3, color="0.4", ls=":", lw=1.0,
                       label=f"tolerance {tolerance_m * 1e3:g} mm")
        if settle is not None:
            ax.axvline(settle, color="0.5", ls=":", lw=1.0, label=f"settling window {settle:g} s")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("|e| (mm; mrad)" if rot and pos else
                      ("|e| (mrad)" if rot else "|e| (mm)"))
        ax.set_title(title, y=1.0)
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
        plain_ticks(ax)
        log_ticks(ax.yaxis)
        fit_margins(fig)
        unlabelled_ticks(fig)
    return fig


def torque_figure(result: SimulationResult, title: str, model=None):
    """Joint torques (N m), named after the URDF's joints, with the effort limits of the run
    (see :func:`_run_limits`; ``model``: a TaskSpaceModel, for a result without them)."""
    n = result.u.shape[1]
    run_limits = _run_limits(result, model)
    labels = [f"τ {name}" for name in _joint_labels(n, run_limits)]
    limits = None
    if run_limits is not None and run_limits.nv == n:  # effort: inf where none
        limits = [(-v, v) if np.isfinite(v) else (None, None) for v in run_limits.effort]
    # the torque that reached the joints (after the actuators' saturation), where recorded
    applied = result.tau if getattr(result, "tau", None) is not None else result.u
    return per_axis_figure(result.t, applied, labels, "(N m)", title, limits=limits,
                           limit_name="effort", limit_unit="N m")


def joint_figure(result: SimulationResult, title: str, model=None):
    """Joint positions (rad) with the position stops of the run (1-dof joints; see
    :func:`_run_limits`)."""
    n = result.q.shape[1]
    run_limits = _run_limits(result, model)
    labels = [f"q {name}" for name in _joint_labels(n, run_limits)]
    limits: list[tuple[float | None, float | None]] | None = None
    if run_limits is not None and run_limits.nv == n:  # nq == nv: a column per joint
        limits = [(float(a), float(b)) if stop else (None, None) for a, b, stop in zip(
            run_limits.lower, run_limits.upper, run_limits.has_position_limit, strict=True)]
    return per_axis_figure(result.t, result.q, labels, "(rad)", title, limits=limits,
                           limit_name="position", limit_unit="rad")


def _fast_fft_length(n: int) -> int:
    """The least length >= n whose only prime factors are 2, 3 and 5."""
    best = 1 << max(n - 1, 0).bit_length()
    power5 = 1
    while power5 < best:
        power35 = power5
        while power35 < best:
            length = power35
            while length < n:
                length *= 2
            best = min(best, length)
            power35 *= 3
        power5 *= 5
    return best


def torque_spectrum_figure(result: SimulationResult, title: str, settle: float = 0.0,
                           model=None):
    """Amplitude spectrum (N m, log) of each joint torque for t >= settle."""
    mask = result.t >= settle
    u = np.asarray(result.u[mask], dtype=float)
    dt = float(result.settings.dt_s)
    n = u.shape[1]
    names = _joint_labels(n, _run_limits(result, model))
    with styled():
        fig, axes = new_figure(n, 1, sharex=True, squeeze=False,
                               figsize=(7.0, 1.8 * n + 0.9))
        if len(u) < 8:
            axes[0, 0].text(0.5, 0.5, "run too short after the settling window",
                            ha="center", transform=axes[0, 0].transAxes)
        else:
            window = np.hanning(len(u))
            # zero-padded to a length of small prime factors: the same spectrum on a grid a
            # little finer, in a fraction of the time (59,001 = 3 x 71 x 277 samples is slow)
            length = _fast_fft_length(len(u))
            freqs = np.fft.rfftfreq(length, dt)
            spectra = 2 * np.abs(np.fft.rfft((u - u.mean(axis=0)) * window[:, None], n=length,
                                             axis=0)) / window.sum()
            for j in range(n):
                amp = spectra[:, j]
                ax = axes[j, 0]
                ax.semilogy(*decimated(freqs[1:], np.maximum(amp[1:], 1e-12),
                                       pixel_columns(fig), log=True),
                            color=f"C{j % 10}", lw=0.8)
                ax.set_ylabel(f"|τ {names[j]}|\n(N m)")
                high = freqs > 10.0  # above the references' frequencies: where chattering is
                if np.any(high[1:]):
                    k = int(np.argmax(np.where(high, amp, -1.0)))
                    ax.plot(freqs[k], amp[k], "v", color="C3", ms=5)
                    # in the right third of the (log) axis the note goes left of the
                    # marker: right of a peak near the Nyquist frequency it leaves the page
                    span = np.log10(freqs[-1] / freqs[1])
                    left = np.log10(freqs[k] / freqs[1]) > 0.67 * span
                    ax.annotate(f"{freqs[k]:.0f} Hz: {amp[k]:.2g} N m", (freqs[k], amp[k]),
                                textcoords="offset points", xytext=(-4, 4) if left else (4, 4),
                                ha="right" if left else "left", fontsize=7)
        axes[-1, 0].set_xlabel(f"frequency (Hz), up to the Nyquist {0.5 / dt:g} Hz")
        axes[-1, 0].set_xscale("log")
        for ax in axes.flat:
            log_ticks(ax.yaxis)
        # the shared frequency axis: decades only (the peaks are annotated with their Hz)
        log_ticks(axes[-1, 0].xaxis, minor=False)
        fig.suptitle(title)
        fit_margins(fig)
        unlabelled_ticks(fig)
    return fig


def sliding_figure(result: SimulationResult, title: str, settle: float):
    labels = [f"s {axis_label(a)}" for a in result.axes]
    units = [unit(a, "(mm/s)", "(mrad/s)") for a in result.axes]
    return per_axis_figure(result.t, result.s * 1e3, labels, units, title, zoom_after=settle)


def phase_figure(result: SimulationResult, title: str):
    """s against ds/dt per task axis (mm/s against mm/s^2), or e against de/dt for a
    controller without a sliding variable."""
    use_s = bool(np.any(result.s))
    y = np.asarray(result.s if use_s else result.e, dtype=float) * 1e3
    dt = float(result.settings.dt_s)
    ydot = np.gradient(y, dt, axis=0)
    n = y.shape[1]
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    name = "s" if use_s else "e"
    with styled():
        fig, axes = new_figure(rows, cols, squeeze=False, figsize=(3.3 * cols, 3.0 * rows + 0.6))
        for k in range(n):
            ax = axes[k // cols, k % cols]
            a = result.axes[k]
            u = unit(a, "mm", "mrad")
            ax.plot(y[:, k], ydot[:, k], color=f"C{k % 10}", lw=0.7)
            ax.plot(y[0, k], ydot[0, k], "o", color="k", ms=4)
            ax.plot(y[-1, k], ydot[-1, k], "s", color="k", ms=4)
            ax.axvline(0, color="0.5", lw=0.6)
            ax.axhline(0, color="0.5", lw=0.6)
            ax.set_xlabel(f"{name} {axis_label(a)} ({u}/s)" if use_s
                          else f"{name} {axis_label(a)} ({u})")
            ax.set_ylabel(f"d{name}/dt ({u}/s²)" if use_s else f"d{name}/dt ({u}/s)")
            plain_ticks(ax, 4)
        for k in range(n, rows * cols):
            axes[k // cols, k % cols].set_visible(False)
        fig.suptitle(title)
        fit_margins(fig)
    return fig


def disturbance_figure(result: SimulationResult, title: str):
    labels = [f"T_d {axis_label(a)}" for a in result.axes]
    units = [unit(a, "(N)", "(N m)") for a in result.axes]
    return per_axis_figure(result.t, result.disturbance, labels, units, title)


def stability_figure(traces: dict, gains: dict, axes_names: list[str] | tuple[str, ...] | None
                     = None, title: str = "Stability conditions (32) and (33) along the run"):
    """Both conditions per task axis, for one or several runs.

    Left column, eq (32): |Delta f_i| (N) against K_i. Right column, eq (33):
    |dD_x,ii/dt| / 2 against A_ii (N s/m). ``traces``/``gains``: {run label: StabilityTrace /
    gains dict (lam, K, A)}. Each run has its colour; its gain is a dashed line of that colour
    with its value in the legend, so equal gains of two runs stay readable.
    """
    n = next(iter(traces.values())).delta_f.shape[1]
    names = list(axes_names) if axes_names is not None else [f"axis {i + 1}" for i in range(n)]
    dashes = [(6, 3), (2, 2), (8, 2, 2, 2), (4, 4)]
    with styled():
        fig, axes = new_figure(n, 2, sharex=True, squeeze=False,
                               figsize=(10.0, 2.1 * n + 1.4))
        columns = pixel_columns(fig)
        for c, (label, tr) in enumerate(traces.items()):
            K = np.asarray(gains[label]["K"], dtype=float)
            A = np.asarray(gains[label]["A"], dtype=float)
            half_dd = 0.5 * np.abs(np.diagonal(tr.dDx_dt, axis1=1, axis2=2))
            for i in range(n):
                lin = not str(names[i]).startswith("rot")
                axes[i, 0].semilogy(*decimated(tr.t, np.maximum(np.abs(tr.delta_f[:, i]), 1e-9),
                                               columns), color=f"C{c}", lw=0.9,
                                    label=f"|Δf| {label}" if i == 0 else None)
                axes[i, 0].axhline(K[i], color=f"C{c}", lw=1.3, dashes=dashes[c % 4],
                                   label=f"K {label} = {K[i]:.3g}")
                axes[i, 1].semilogy(*decimated(tr.t, np.maximum(half_dd[:, i], 1e-9), columns),
                                    color=f"C{c}", lw=0.9,
                                    label=f"|dD/dt|/2 {label}" if i == 0 else None)
                axes[i, 1].axhline(A[i, i], color=f"C{c}", lw=1.3, dashes=dashes[c % 4],
                                   label=f"A {label} = {A[i, i]:.3g}")
                axes[i, 0].set_ylabel(f"{names[i]}\n{'(N)' if lin else '(N m)'}")
                _log_floor(axes[i, 0], np.abs(tr.delta_f[:, i]), K[i])
                _log_floor(axes[i, 1], half_dd[:, i], A[i, i])
                axes[i, 1].set_ylabel("(N s/m)" if lin else "(N m s/rad)")
        axes[0, 0].set_title("(32): |Δf_i| must stay below K_i", fontsize=9, y=1.0)
        axes[0, 1].set_title("(33): |dD_x,ii/dt| / 2 must stay below A_ii", fontsize=9, y=1.0)
        for ax in axes.flat:
            log_ticks(ax.yaxis)
        time_axis = axes[0, 0].xaxis  # shared by all panels
        time_axis.set_major_locator(InView(time_axis.get_major_locator()))
        for c in range(2):
            axes[-1, c].set_xlabel("time (s)")
        # legends under the panels, off the data
        legend_rows = 0
        for c in range(2):
            handles, labels = [], []
            for i in range(n):
                for h, lab in zip(*axes[i, c].get_legend_handles_labels(), strict=True):
                    if lab not in labels:
                        handles.append(h)
                        labels.append(lab)
            # under the tick labels and x label, whatever the panel's height
            offset = transforms.offset_copy(axes[-1, c].transAxes, fig=fig,
                                            y=-room_below_pt(axes[-1, c]), units="points")
            axes[-1, c].legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                               bbox_transform=offset, ncol=2, fontsize=7, frameon=False)
            legend_rows = max(legend_rows, -(-len(labels) // 2))
        fig.suptitle(title)
        fit_margins(fig, below_pt=legend_height_pt(legend_rows, 7.0))
        unlabelled_ticks(fig)
    return fig


def _log_floor(ax, data: np.ndarray, line: float) -> None:
    """Start a log axis a decade under the data's 2nd percentile (not at a lone near-zero
    sample), and at most four decades under the line."""
    positive = data[data > 0]
    low = float(np.percentile(positive, 2)) if positive.size else line
    bottom = max(min(low, line) / 10, line * 1e-4) if line > 0 else low / 10
    # the top too: setting the bottom alone freezes the top at the first run's, which would
    # push a later run's larger gain line off the panel
    top = 2.0 * max(float(np.max(positive)) if positive.size else line, line, bottom)
    previous = getattr(ax, "_taskspace_range", None)  # several runs share the panel
    if previous is not None:
        bottom, top = min(previous[0], bottom), max(previous[1], top)
    ax._taskspace_range = (bottom, top)  # type: ignore[attr-defined]
    ax.set_ylim(bottom, top)


def run_stability_trace(result: SimulationResult, model, stride: int = 10):
    """The stability trace of a run of a sliding-mode law on its true ``model``, or None."""
    from taskspace_fsmc.stability import has_sliding_gains, stability_trace

    gains = result.gains or {}
    if not has_sliding_gains(gains) or model is None:
        return None

    return stability_trace(result, model, np.asarray(gains["lam"], dtype=float), stride=stride)


def figure_builders(result: SimulationResult, name: str, settle: float, model=None,
                    trace=None, tolerance_m: float | None = None) -> dict[str, Any]:
    """{key: a function drawing that figure of the run}, for :func:`run_figures`."""
    builders: dict[str, Any] = {
        "trajectory": lambda: trajectory_figure(result, f"{name}: desired and actual"),
        "errors": lambda: error_figure(result, f"{name}: tracking error", settle),
        "error_norm": lambda: error_norm_figure(result, f"{name}: tracking error norm", settle,
                                                tolerance_m),
        "torques": lambda: torque_figure(result, f"{name}: joint torques", model),
        "joints": lambda: joint_figure(result, f"{name}: joint positions", model),
        "torque_spectrum": lambda: torque_spectrum_figure(
            result, f"{name}: torque spectrum after {settle:g} s", settle, model),
        "disturbance": lambda: disturbance_figure(result, f"{name}: disturbance"),
        "phase": lambda: phase_figure(result, f"{name}: phase portrait"),
    }
    if np.any(result.s):  # controllers without a sliding variable record zeros
        builders["sliding"] = lambda: sliding_figure(result, f"{name}: sliding variable", settle)
    if trace is None:
        trace = run_stability_trace(result, model)
    if trace is not None:
        builders["stability"] = lambda: stability_figure(
            {name: trace}, {name: result.gains}, [axis_label(a) for a in result.axes])
    return builders


def run_figures(result: SimulationResult, name: str, settle: float, model=None,
                trace=None, tolerance_m: float | None = None) -> dict[str, Figure]:
    """The figures of one run, {key: Figure}; keys as in :data:`CAPTIONS`.

    ``model`` (the plant's TaskSpaceModel) names the joints, draws their limits and gives
    the stability trace when ``trace`` is None.
    """
    builders = figure_builders(result, name, settle, model, trace, tolerance_m)
    return {key: build() for key, build in builders.items()}


#: CPU seconds to draw and save each figure of a 60 s run, as (figure, per task axis, per
#: joint): per panel, matplotlib's axes, ticks and text cost about the same whatever the run
#: (measured on two_link and panda, best of 3); the heaviest are drawn first
_DRAW_COST = {"trajectory": (0.25, 0.0, 0.0), "error_norm": (0.25, 0.0, 0.0),
              "errors": (0.1, 0.22, 0.0), "sliding": (0.1, 0.2, 0.0),
              "torques": (0.1, 0.0, 0.09), "joints": (0.1, 0.0, 0.09),
              "torque_spectrum": (0.1, 0.0, 0.12), "disturbance": (0.1, 0.09, 0.0),
              "phase": (0.1, 0.11, 0.0), "stability": (0.1, 0.3, 0.0)}
_UNCLAIMED, _PARENT, _CHILD = 0, 1, 2


def _draw_cost(key: str, n_axes: int, n_joints: int) -> float:
    """The expected cost of figure ``key`` (see :data:`_DRAW_COST`; 0.5 if not listed)."""
    base, per_axis, per_joint = _DRAW_COST.get(key, (0.5, 0.0, 0.0))
    return base + per_axis * n_axes + per_joint * n_joints


def _draw_and_save(builders: dict[str, Any], keys: list[str], out: Path) -> None:
    for key in keys:
        save(builders[key](), out / f"{key}.png", crop=False)


def _draw_claimed(builders: dict[str, Any], order: list[str], claims, me: int,
                  out: Path) -> None:
    """Draw the figures of ``order`` that no process has claimed yet, claiming each in turn
    (``claims``: a shared array, one flag per key): two processes share the work whatever
    else each has to do and however the machine's other load slows either."""
    while True:
        with claims.get_lock():
            free = next((i for i, c in enumerate(claims) if c == _UNCLAIMED), None)
            if free is None:
                return
            claims[free] = me
        _draw_and_save(builders, [order[free]], out)


def write_run_figures(result: SimulationResult, name: str, out_dir: str | Path,
                      settle: float, model=None, trace=None,
                      parallel: bool = True, alongside=None) -> dict[str, Path]:
    """Write the figures of one run as PNGs, and figures.md: each with its caption.

    Returns {key: path}. See :func:`run_figures` for ``model`` and ``trace``. With
    ``parallel`` (default) and two or more cores, a forked process and this one draw the
    figures, heaviest first, each taking the next one not yet taken (matplotlib holds the
    GIL, so threads would not help); where fork is not available, or the child fails, this
    process draws the child's too. ``alongside``: a function of no arguments (other output
    of the command, e.g. writing the time series) run in this process while the forked one
    draws, else before drawing.
    """
    import multiprocessing as mp
    import os

    out = Path(out_dir)
    builders = figure_builders(result, name, settle, model, trace)
    order = sorted(builders, key=lambda k: -_draw_cost(k, len(result.axes),
                                                       np.shape(result.u)[1]))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    if not (parallel and cores > 1 and len(order) > 1 and "fork" in mp.get_all_start_methods()):
        if alongside is not None:
            alongside()
        _draw_and_save(builders, order, out)
    else:
        context = mp.get_context("fork")
        claims = context.Array("b", len(order))  # zeros: _UNCLAIMED
        child = context.Process(target=_draw_claimed, args=(builders, order, claims, _CHILD,
                                                            out), daemon=True)
        child.start()
        try:
            if alongside is not None:
                alongside()
            _draw_claimed(builders, order, claims, _PARENT, out)
        finally:
            child.join()
        if child.exitcode != 0:  # drawn here: a real error is raised here
            _draw_and_save(builders, [k for i, k in enumerate(order)
                                      if claims[i] == _CHILD], out)
    lines = [f"# Figures of {name}", ""]
    for key in builders:
        lines += [f"![{key}]({key}.png)", "", f"*{key}.png*: {CAPTIONS[key]}", ""]
    atomic_write_text(out / "figures.md", "\n".join(lines))
    return {key: out / f"{key}.png" for key in builders}
