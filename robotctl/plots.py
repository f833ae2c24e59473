"""PNG plots of runs and learned values (matplotlib, imported only here, drawing off-screen)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import atomic_write
from robotctl.learners.base import Policy
from robotctl.loop.controller import STAGES
from robotctl.profiling.profiler import PHASES, ProfileResult
from robotctl.tasks import RF_TASKS


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, *, dpi: int) -> None:
    """Write ``fig`` as a PNG to ``path`` through a new temporary file in the same folder,
    renamed over ``path``: a symlink planted at ``path`` is replaced, its target never written."""
    atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi))


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def headline(summaries: Mapping[str, dict]) -> str:
    """The figure per episode of these runs' task: ``"return"`` if every run's is an RF task
    (:data:`~robotctl.tasks.RF_TASKS`: no distance to a goal), else
    ``"final_distance"``."""
    tasks = {s.get("task") for s in summaries.values()}
    return "return" if tasks and tasks <= set(RF_TASKS) else "final_distance"


def learning_curve(summaries: Mapping[str, dict], path: Path, *, title: str = "") -> None:
    """Final distance per episode (top) and exploration probability (bottom), one line per run;
    the return per episode instead for tasks without a distance (:func:`headline`).

    Each summary holds ``episodes``, dicts with ``index``, ``final_distance`` and ``return``,
    and ``explore_p`` if known; a null (None) or NaN value is a gap in its line. A summary's
    greedy ``evaluation`` (if any) is drawn right of its last episode: each evaluation
    episode's figure as a dot, their mean as a bar.
    """
    plt = _pyplot()
    figure = headline(summaries)
    listed, mean = (("final_distance", "mean_final_distance") if figure == "final_distance"
                    else ("returns", "mean_return"))
    fig, (top, bottom) = plt.subplots(
        2, 1, sharex=True, figsize=(7, 5.5), gridspec_kw={"height_ratios": [3, 1.3]}
    )
    for label, summary in summaries.items():
        episodes = summary["episodes"]
        x = [e["index"] + 1 for e in episodes]
        (line,) = top.plot(x, [_or_nan(e[figure]) for e in episodes], marker="o",
                           ms=3, label=label)
        evaluation = summary.get("evaluation")
        if evaluation and evaluation.get(mean) is not None:
            at = (x[-1] if x else 0) + 2
            values = [_or_nan(d) for d in evaluation[listed]]
            top.scatter(np.full(len(values), at), values, s=10, color=line.get_color(),
                        alpha=0.5)
            top.hlines(evaluation[mean], at - 0.8, at + 0.8, color=line.get_color(), lw=2.5,
                       label=f"{label}, greedy: mean {evaluation[mean]:.4g} "
                             f"over {evaluation['episodes']}")
        bottom.plot(x, [_or_nan(e.get("explore_p")) for e in episodes], label=label)
    if figure == "final_distance":
        top.set_ylabel("final distance (normalised)")
        top.set_ylim(bottom=0)
    else:
        top.set_ylabel("return (sum of rewards)")
    top.grid(alpha=0.3)
    top.legend()
    top.set_title(title)
    bottom.set_ylabel("P(exploratory action)")
    bottom.set_xlabel("episode")
    bottom.set_ylim(0, 1)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path, dpi=110)
    plt.close(fig)


def value_surface(
    policy: Policy, state: np.ndarray, path: Path, *, resolution: int = 81, title: str = ""
) -> None:
    """Q(state, (left, right)) over the action square [-1, 1]^2, with the wires if it has them."""
    plt = _pyplot()
    grid = np.linspace(-1.0, 1.0, resolution)
    left, right = np.meshgrid(grid, grid)
    actions = np.column_stack([left.ravel(), right.ravel()])
    q = policy.q_values(np.asarray(state, float), actions).reshape(left.shape)
    fig, ax = plt.subplots(figsize=(6, 5))
    mesh = ax.pcolormesh(left, right, q, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="Q")
    wires = getattr(policy, "wires", None)
    if wires is not None:
        u, _ = wires(np.asarray(state, float))
        ax.scatter(u[:, 0], u[:, 1], c="white", edgecolors="black", s=40, label="wires")
    best = policy.greedy(np.asarray(state, float))
    ax.scatter([best[0]], [best[1]], marker="*", c="red", s=160, label="greedy action")
    ax.set_xlabel("left wheel")
    ax.set_ylabel("right wheel")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or f"Q at state ({', '.join(f'{x:.2f}' for x in state)})")
    fig.tight_layout()
    _save(fig, path, dpi=110)
    plt.close(fig)


def error_curves(results: Mapping[str, dict], path: Path, *, title: str = "") -> None:
    """The parameter test's error curves (the seed's Fig. 22): per learner the mean test error
    after each training sample, a band of one standard deviation across repeats, its guessing
    line (dashed) and its crossing. Each result is ``robotctl evaluate``'s JSON."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, r in results.items():
        x = np.asarray(r["samples"])
        mean, sd = np.asarray(r["curve_mean"]), np.sqrt(np.asarray(r["curve_var"]))
        (line,) = ax.plot(x, mean, label=f"{label} (crossing: {r['crossing_sample'] or 'none'})")
        ax.fill_between(x, mean - sd, mean + sd, color=line.get_color(), alpha=0.2, lw=0)
        ax.axhline(r["guess_error"], color="red", ls="--", lw=1)
        if r["crossing_sample"] is not None:
            ax.axvline(r["crossing_sample"], color=line.get_color(), ls=":", lw=1)
    ax.plot([], [], color="red", ls="--", lw=1, label="guessing (best constant)")
    ax.set_xlabel("training samples presented")
    ax.set_ylabel("mean absolute error on the test set")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path, dpi=110)
    plt.close(fig)


def goal_curves(results: dict, path: Path, *, title: str = "") -> None:
    """``robotctl experiment corridor``'s results as curves: per condition, the share of its
    trials whose episode ``e`` reached the goal, against ``e``; the baseline's share as a line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in results["conditions"]:
        trials = c["per_trial"]
        n = max(len(t["episodes"]) for t in trials)
        share = [np.mean([t["episodes"][e]["outcome"] == "goal" for t in trials
                          if e < len(t["episodes"])]) for e in range(n)]
        ax.plot(range(1, n + 1), share, marker="o", ms=3,
                label=f"p_sup {c['p_supervisor']:g}, alpha {c['alpha']:g}")
    b = results["baseline"]
    ax.axhline(b["goal_trials"] / b["trials"], color="k", ls="--", lw=1,
               label="supervisor alone")
    ax.set_xlabel("episode")
    ax.set_ylabel("share of trials reaching the goal")
    ax.set_ylim(-0.02, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path, dpi=100)
    plt.close(fig)


def upa_trajectories(trajectories: Mapping[str, dict], path: Path, *, title: str = "") -> None:
    """Observers (top) and theta (bottom) per iteration, one colour per run; ``trajectories``
    maps a label to a ``dynamic_upa.json`` (or tune-rf) result with ``trajectory`` rows
    ``{"iteration", "theta_plus", "theta_minus", "observed_plus", "observed_minus"}``."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, (label, result) in enumerate(trajectories.items()):
        rows = result["trajectory"]
        it = [r["iteration"] for r in rows]
        colour = f"C{k % 10}"
        top.plot(it, [r["observed_plus"] for r in rows], color=colour, label=f"{label}: n+")
        top.plot(it, [r["observed_minus"] for r in rows], color=colour, ls="--",
                 label=f"{label}: n-")
        bottom.plot(it, [r["theta_plus"] for r in rows], color=colour, label=f"{label}: theta+")
        bottom.plot(it, [r["theta_minus"] for r in rows], color=colour, ls="--",
                    label=f"{label}: theta-")
        top.axhline(result["p_plus"], color=colour, lw=0.5)
        top.axhline(result["p_minus"], color=colour, lw=0.5, ls="--")
    top.set_ylabel("observed proportion (window)")
    bottom.set_ylabel("RF parameter")
    bottom.set_xlabel("iteration")
    top.legend(fontsize=7, ncol=2)
    bottom.legend(fontsize=7, ncol=2)
    if title:
        top.set_title(title)
    fig.tight_layout()
    _save(fig, path, dpi=110)
    plt.close(fig)


def arm_curves(result: dict, path: Path, *, title: str = "") -> None:
    """``robotctl experiment arm-bounds``'s training indicators per move (the seed's Figs. 4.3
    and 4.4): overbounds per iteration, the average distance to the nearest limit (rad), the
    sum of reinforcements and the hidden units; the test's and the baseline's overbounds in
    the legend of the first."""
    plt = _pyplot()
    curves = result["curves"]
    it = np.arange(1, len(curves["overbound"]) + 1)
    rewards = np.array([0.0 if r is None else r for r in curves["reward"]])
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    test, base = result["test"], result["baseline"]
    axes[0].plot(it, np.cumsum(curves["overbound"]) / it,
                 label=f"greedy test: {test['overbounds']} in {test['moves']} moves; "
                       f"{base['policy']}: {base['overbounds']}")
    axes[0].set_ylabel("#overbounds / it.")
    axes[0].legend(fontsize=8)
    axes[1].plot(it, np.cumsum(curves["distance"]) / it)
    axes[1].set_ylabel("average distance\nto the nearest limit (rad)")
    axes[2].plot(it, np.cumsum(rewards))
    axes[2].set_ylabel("sum of\nreinforcements")
    axes[3].plot(it, curves["units"])
    axes[3].set_ylabel("hidden units")
    axes[3].set_xlabel("iteration (move)")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.subplots_adjust(left=0.14, right=0.97, top=0.95, bottom=0.07, hspace=0.12)
    _save(fig, path, dpi=100)  # fixed margins: tight_layout would double the drawing time
    plt.close(fig)


def profile_histograms(result: ProfileResult, path: Path, *, title: str = "") -> None:
    """A PNG of a profile's every stage distribution, idle and busy overlaid, log-x."""
    plt = _pyplot()
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    panels: list[tuple[str, str, dict[str, list[float]]]] = []
    names = [n for n in STAGES if any(n in s.stages for s in result.phases.values())]
    for name in names:
        panels.append((name, "ms", {p: result.phases[p].stages.get(name, []) for p in PHASES}))
    panels.append(("loop - action", "ms", {p: result.phases[p].loop for p in PHASES}))
    panels.append(("sensing age", "ms", {p: result.phases[p].sensing_age for p in PHASES}))
    panels.append(("swap", "us", {p: result.phases[p].swap for p in PHASES}))
    panels.append(("learner learn / publish", "ms", {
        "learn": [u.learn_s for u in result.updates],
        "publish": [u.publish_s for u in result.updates]}))
    cols = 3
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows), squeeze=False)
    for ax, (label, unit, series) in zip(axes.flat, panels, strict=False):
        scale = 1e6 if unit == "us" else 1e3
        data = {k: np.asarray(v, float)[np.isfinite(v)] * scale for k, v in series.items()}
        positive = np.concatenate([d[d > 0] for d in data.values()] + [np.empty(0)])
        if len(positive):
            lo, hi = positive.min() / 1.2, positive.max() * 1.2
            bins = np.geomspace(lo, hi, 50)
            for key, d in data.items():
                if len(d):
                    ax.hist(np.clip(d, lo, None), bins=bins, histtype="stepfilled", alpha=0.55,
                            label=f"{key} ({len(d)})")
            ax.set_xscale("log")
            subs = (1.0, 2.0, 5.0) if hi / lo < 100 else (1.0,)
            ax.xaxis.set_major_locator(LogLocator(base=10, subs=subs))
            ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path, dpi=100)
    plt.close(fig)


def median_curves(curves: Mapping[str, list[list[float]]], path: Path, *, threshold: float,
                  title: str = "") -> None:
    """The median over runs of each learner's final distance per episode (log y), with a
    dashed line at ``threshold``; ``curves``: learner -> one list per run (NaN: no distance)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for name, runs in curves.items():
        n = min(len(c) for c in runs)
        median = np.nanmedian(np.array([c[:n] for c in runs], float), axis=0)
        ax.plot(np.arange(1, n + 1), median, marker="o", ms=3, label=name)
    ax.axhline(threshold, color="grey", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("final distance (normalised), median over seeds")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    _save(fig, path, dpi=110)
    plt.close(fig)


def soak_curves(samples: list[dict], path: Path) -> None:
    """A long run's resident memory, loop p99 and store size over time (``bench.soak``'s
    samples: ``t_min``, ``rss_mb``, ``loop_p99_ms``, ``store_mb``)."""
    plt = _pyplot()
    t = [s["t_min"] for s in samples]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, key, label in zip(axes, ("rss_mb", "loop_p99_ms", "store_mb"),
                              ("resident memory, MB", "loop p99, ms", "run.db + WAL, MB"),
                              strict=True):
        ax.plot(t, [s[key] for s in samples], ".-")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("minutes")
    axes[0].set_title("robotctl run on the simulator, realtime")
    fig.tight_layout()
    _save(fig, path, dpi=100)
    plt.close(fig)
