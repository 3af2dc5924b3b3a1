"""Studies: many runs of one case over its random draws (Monte Carlo), summarised.

Run k of a study is the template case with its seed replaced by :func:`run_seed` (S, k); from
that seed it draws what a single run of the case would draw (:func:`afismc.case.draw`: plant
masses and inertias within ``uncertainty.param_spread``, encoder noise, disturbance amplitudes
within ``disturbance_spread``), so run k of a study *is* ``afismc run`` of that case with that seed.
The runs go through :func:`afismc.simulate.run_batch` (the one compiled tick, one run per core at
a time, metrics accumulated online).  A diverging run stops (``ok`` false, with the time); the
others go on.
"""

from __future__ import annotations

import dataclasses
import json
import resource
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .case import CaseConfig
from .config import ConfigError, param, to_dict
from .metrics import ALL_METRICS
from .results import BatchResult
from .simulate import run_batch


@dataclass(frozen=True)
class MonteCarloConfig:
    """A Monte Carlo study (an experiment file's ``[montecarlo]`` table)."""
    runs: int = param(1000, ge=1, le=1_000_000, doc="number of runs")
    seed: int = param(0, ge=0, doc="study seed; run k gets run_seed(seed, k)")
    case: str = param("", doc="name of the template case; empty = the file's first case")
    threads: int = param(0, ge=0, doc="threads for the runs; 0 = every core")


def run_seed(study_seed: int, k: int) -> int:
    """The seed of run k of a study (independent streams from one SeedSequence)."""
    return int(np.random.SeedSequence([int(study_seed), int(k)]).generate_state(1, np.uint32)[0])


#: per-run metrics of a study's summary (names and meanings of :mod:`afismc.metrics`)
RUN_METRICS = {k: ALL_METRICS[k] for k in ("rms_rad", "max_abs_error_rad", "iae_rad_s", "itae_rad_s2",
                                            "control_energy_nm2_s", "saturation_fraction", "cartesian_rms_m",
                                            "ise_rad2_s", "chattering_nm_per_s")}


# --- a study from an experiment file --------------------------------------------------------

def study_cases(exp, mc: MonteCarloConfig) -> list[CaseConfig]:
    """The cases of a study: the template case with run seeds (and names) of runs 0..N-1."""
    if mc.case:
        matches = [c for c in exp.cases if c.name == mc.case]
        if not matches:
            raise ConfigError(f"{exp.path}: montecarlo.case = {mc.case!r} is not a case; allowed: "
                              + ", ".join(repr(c.name) for c in exp.cases))
        template = matches[0]
    else:
        template = exp.cases[0]
    u = template.uncertainty
    if not (u.param_spread or u.disturbance_spread or u.noise_q_rad or u.noise_dq_rad_s):
        raise ConfigError(f"{exp.path}: case {template.name!r} draws nothing: set uncertainty.param_spread, "
                          "disturbance_spread or encoder noise for a Monte Carlo study")
    return [dataclasses.replace(template, name=f"{template.name}#{k}", seed=run_seed(mc.seed, k))
            for k in range(mc.runs)]


PERCENTILES = (5, 25, 50, 75, 95)


def summarize(exp, mc: MonteCarloConfig, res: BatchResult) -> dict:
    """The study's summary.json: config, timing, percentiles per metric and every run."""
    c0 = res.cases[0]
    pct = {}
    for key in RUN_METRICS:
        v = res.metrics[key][res.ok]
        pct[key] = ({f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
                    | {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
                    if len(v) else None)
    sim_s = res.steps * c0.control_period_s
    runs = []
    for i, case in enumerate(res.cases):
        runs.append({"run": i, "seed": case.seed, "ok": bool(res.ok[i]),
                     "failed_at_s": None if np.isnan(res.failed_at_s[i]) else float(res.failed_at_s[i]),
                     "link_scales": res.link_scales[i].tolist(),
                     "metrics": {k: (None if np.isnan(res.metrics[k][i]) else float(res.metrics[k][i]))
                                 for k in RUN_METRICS}
                     | {"rms_per_joint_rad": res.metrics["rms_per_joint_rad"][i].tolist()}})
    return {
        "experiment": exp.name,
        "description": exp.description,
        "montecarlo": to_dict(mc) | {
            "template_case": c0.name.split("#")[0],
            "sim_seconds_each": sim_s,
            "wall_seconds": res.wall_s,
            "env_steps_per_s": len(res.cases) * res.steps / res.wall_s,
            "failed": int((~res.ok).sum()),
            "peak_rss_mb": peak_rss_mb(),
            "timings_s": res.timings,
        },
        "metric_units": RUN_METRICS,
        "percentiles": pct,
        "template_config": to_dict(dataclasses.replace(c0, name=c0.name.split("#")[0])),
        "runs": runs,
    }


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_study(exp, mc: MonteCarloConfig, out_root: Path = Path("runs"),
              progress=None) -> tuple[BatchResult, dict]:
    """Run a study; write summary.json, runs.csv and a histogram under ``<out_root>/<name>/``."""
    cases = study_cases(exp, mc)
    res = run_batch(cases, threads=mc.threads, progress=progress)
    summary = summarize(exp, mc, res)
    out = Path(out_root) / exp.name
    out.mkdir(parents=True, exist_ok=True)
    summary["files"] = {"summary": str(out / "summary.json"), "runs_csv": str(out / "runs.csv"),
                        "histogram": str(out / "histogram.png")}
    _write_csv(res, out / "runs.csv")
    _histogram(res, out / "histogram.png", f"{exp.name}: {len(cases)} runs of {summary['montecarlo']['template_case']}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return res, summary


def _write_csv(res: BatchResult, path: Path) -> None:
    n = res.metrics["rms_per_joint_rad"].shape[1]
    head = (["run", "seed", "ok", "failed_at_s"] + [f"link{j + 1}_scale" for j in range(res.link_scales.shape[1])]
            + list(RUN_METRICS) + [f"rms_joint{j + 1}_rad" for j in range(n)])
    lines = [",".join(head)]
    for i, case in enumerate(res.cases):
        row = [str(i), str(case.seed), str(bool(res.ok[i])), repr(float(res.failed_at_s[i]))]
        row += [repr(float(x)) for x in res.link_scales[i]]
        row += [repr(float(res.metrics[k][i])) for k in RUN_METRICS]
        row += [repr(float(x)) for x in res.metrics["rms_per_joint_rad"][i]]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def _histogram(res: BatchResult, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, label in ((axes[0], "rms_rad", "joint RMS error (rad)"),
                           (axes[1], "max_abs_error_rad", "max |e| (rad)")):
        v = res.metrics[key][res.ok]
        ax.hist(v, bins=40, color="#4c72b0")
        for p in (5, 50, 95):
            if len(v):
                x = np.percentile(v, p)
                ax.axvline(x, color="k", ls="--" if p != 50 else "-", lw=0.8)
                ax.text(x, ax.get_ylim()[1] * 0.95, f"p{p}", rotation=90, va="top", ha="right", fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 3))
    fig.suptitle(title + (f" ({int((~res.ok).sum())} diverged)" if not res.ok.all() else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
