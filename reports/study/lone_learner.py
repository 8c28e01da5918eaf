"""The lone-learner study's table (docs/studies.md), from the collected curves of
sweeps/lone_learner_study.yaml, shipped in results/study/ (or your own rerun:
`obslearn sweep sweeps/lone_learner_study.yaml`, `obslearn collect ...`, then
runs/lone_learner_study/study.curves.parquet):

    pip install polars
    python3 reports/study/lone_learner.py results/study/lone_learner_study.curves.parquet

The global-view study (sweeps/global_lone_learner_study.yaml) takes its defaults from the
figure-2 jobs of stride 1, which are the same jobs (results/study/global_view_stride1.*);
name that table second, with KEY=VALUE for
what the study's profile fixes, and its rows of the study's variants and seeds become the
`defaults` setting:

    python3 reports/study/lone_learner.py results/study/global_lone_learner_study.curves.parquet \
        results/study/global_view_stride1.curves.parquet memory=32

Where the study has the key as an axis of its own (sweeps/global_stride_study.yaml runs
memory 0 and 32), KEY=VALUE also selects the study's jobs:

    python3 reports/study/lone_learner.py results/study/global_stride_study.curves.parquet \
        results/study/global_view_stride1.curves.parquet memory=0

Per job: the steps to goal at the start (the first 2.5% of the stage, a uniform policy), the
break-out step (the first point from which the steps to goal, smoothed over 2.5% of the stage,
stay below 75% of the start for the next 5% of it) and the final steps to goal (the last 10%
of the stage, episode-weighted, as the figures compute it). Then per setting and variant, the
mean over seeds; break-out as each seed's, "-" where a seed never broke out.
"""

import sys

import polars as pl

SMOOTH = 5  # bins of 0.5% of the stage each (200 per stage)
HOLD = 10


def per_job(curves: pl.DataFrame) -> list[dict]:
    rows = []
    for key, job in curves.sort("bin").group_by(["setting", "channels", "seed"], maintain_order=True):
        bins = job["bin"].to_list()
        steps = job["mean_steps"].to_list()
        weight = job["episodes"].to_list()
        stage_steps = job["stage_steps"][0]
        smooth = []
        for i in range(len(steps)):
            lo = max(0, i - SMOOTH + 1)
            w = sum(weight[lo : i + 1])
            smooth.append(sum(s * v for s, v in zip(steps[lo : i + 1], weight[lo : i + 1])) / w)
        start = smooth[SMOOTH - 1]
        breakout = None
        for i in range(SMOOTH - 1, len(smooth) - HOLD):
            if all(v < 0.75 * start for v in smooth[i : i + HOLD]):
                breakout = (bins[i] + 1) * stage_steps / 200
                break
        tail = [(s, v) for b, s, v in zip(bins, steps, weight) if b >= 180]
        final = sum(s * v for s, v in tail) / sum(v for _, v in tail)
        setting, channels, seed = key
        rows.append(dict(setting=setting, channels=channels, seed=seed, start=start, breakout=breakout, final=final))
    return rows


def with_defaults(study: pl.DataFrame, baseline: pl.DataFrame, fixed: list[str]) -> pl.DataFrame:
    """The study's curves after the baseline's jobs of the same variants and seeds, and of the
    `fixed` KEY=VALUE settings."""
    keys = {k: study[k].unique().to_list() for k in ["channels", "seed"]}
    keys.update({k: [v] for k, v in (f.split("=", 1) for f in fixed)})
    for key, values in keys.items():
        baseline = baseline.filter(pl.col(key).is_in(values))
    baseline = baseline.with_columns(pl.lit("defaults").alias("setting")).select(study.columns)
    return pl.concat([baseline, study])


def main(path: str, baseline: str | None = None, *fixed: str) -> None:
    curves = pl.read_parquet(path)
    # A study with the fixed key as an axis of its own (memory 0 and 32) is read at that value.
    for key, value in (f.split("=", 1) for f in fixed):
        if key in curves.columns:
            curves = curves.filter(pl.col(key) == value)
    if baseline is not None:
        curves = with_defaults(curves, pl.read_parquet(baseline), list(fixed))
    rows = per_job(curves)
    table = pl.DataFrame(rows)
    print(table)
    print()
    print("| setting | variant | start | break-out step (per seed) | final steps to goal (mean; per seed) |")
    print("|---|---|---|---|---|")
    for (setting, channels), group in table.group_by(["setting", "channels"], maintain_order=True):
        g = group.sort("seed")
        breakouts = ", ".join("-" if b is None else f"{b / 1000:.0f}k" for b in g["breakout"].to_list())
        finals = ", ".join(f"{f:.1f}" for f in g["final"].to_list())
        print(
            f"| {setting} | {channels} | {g['start'].mean():.1f} | {breakouts} | {g['final'].mean():.1f}; {finals} |"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
