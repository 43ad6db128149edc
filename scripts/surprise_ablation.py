"""Which of seed A's claims hold under each reading the paper leaves open (issue 15, item 4).

Each cell is the shipped config with a few keys changed; each runs `--seeds` seeds (a curious
and a control run each) and is summarised by how many seeds each of the paper's claims holds on
(`surprise_metrics.CLAIMS`; reproduced: ≥ 90 % of the seeds). The readings:

  Z steps   `on_policy_surprise`: Z over only the steps with ρ > 0 ("ρ>0"), or over all ("all")
  sign      `unsigned_surprise`, `draw_cumulant`: |Z| ("|Z|"), or signed Z with the draw,
            −current, as the cumulant ("+draw")
  pick      `pick_others`: Eq. 2's random pick over all policies ("all") or the others ("j≠i")
  noise     `[world] sensor_noise`: the webcam's, current's and wheels' noise off or on
  Z from    `[run] surprise_from_minutes`: Z measured from the first step ("0") or from the end
            of phase 1's first minute ("1 min"), its averages starting from zero then
  range     `[agent] current_scale`: the current (mA) the rotation GVF's trace tiling spans
            (16 tiles of 1/16 of it); the paper's "observed battery current" leaves it open
  at a wall `[agent] curious_turns_away`: the curious forward policy pushes at a wall it bumps
            for the rest of its k-block ("push", paper-literal) or turns away as the non-reactive
            behaviour does ("turn away")
  load      `[run] payload_kg`: the paper's 5 lb (2.3 kg), or none: a null cell, the same runs
            with nothing changed at the payload's time, which says how often each claim "holds"
            when there is no load to be surprised by (a claim that holds there as often as with
            the load does not measure the load)

Usage:
  python scripts/surprise_ablation.py --seeds 10 --markdown docs/surprise_ablation.md
  python scripts/surprise_ablation.py --cells shipped,literal --seeds 2   # some cells only

Every cell's run directory (metrics.json, figures) stays under --out/<cell>; a cell already
finished there is read back rather than run again, so a stopped sweep can be continued.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from curio.experiments import surprise  # noqa: E402
from curio.experiments import surprise_metrics as sm  # noqa: E402

# cell -> the readings it changes from the shipped config (the keys of `READINGS`)
READINGS = (
    "on_policy",
    "unsigned",
    "draw",
    "others",
    "noise",
    "surprise_from",
    "current_scale",
    "turn_away",
    "payload_kg",
)
# the shipped config's readings (configs/surprise_pen.toml)
_SHIPPED = dict(
    on_policy=True,
    unsigned=False,
    draw=True,
    others=True,
    noise=True,
    surprise_from=1.0,
    turn_away=True,
)
CELLS = {
    "main-before": dict(
        on_policy=True, unsigned=True, draw=False, others=False, noise=False, surprise_from=0.0
    ),
    "noise": dict(
        on_policy=True, unsigned=True, draw=False, others=False, noise=True, surprise_from=0.0
    ),
    "noise+signed": dict(
        on_policy=True, unsigned=False, draw=True, others=False, noise=True, surprise_from=0.0
    ),
    "noise+others": dict(
        on_policy=True, unsigned=True, draw=False, others=True, noise=True, surprise_from=0.0
    ),
    "noise+signed+others": dict(
        on_policy=True, unsigned=False, draw=True, others=True, noise=True, surprise_from=0.0
    ),
    "quiet+signed+others": dict(
        on_policy=True, unsigned=False, draw=True, others=True, noise=False, surprise_from=0.0
    ),
    "all-steps+signed+others": dict(
        on_policy=False, unsigned=False, draw=True, others=True, noise=True, surprise_from=0.0
    ),
    "literal": dict(
        on_policy=False, unsigned=False, draw=True, others=False, noise=True, surprise_from=0.0
    ),
    # Z measured after phase 1's first minute (learning from w = 0): issue 15's second round
    "noise+signed+others+from1": dict(
        on_policy=True, unsigned=False, draw=True, others=True, noise=True, surprise_from=1.0
    ),
    "literal+from1": dict(
        on_policy=False, unsigned=False, draw=True, others=False, noise=True, surprise_from=1.0
    ),
    # when the averages start, either side of the shipped minute: does the cut decide it?
    "noise+signed+others+from0.5": dict(
        on_policy=True, unsigned=False, draw=True, others=True, noise=True, surprise_from=0.5
    ),
    "noise+signed+others+from5": dict(
        on_policy=True, unsigned=False, draw=True, others=True, noise=True, surprise_from=5.0
    ),
    # the trace tiling over 0–750 mA, about the range the pen's current spans (213–749 mA)
    "noise+signed+others+from1+range750": dict(
        on_policy=True,
        unsigned=False,
        draw=True,
        others=True,
        noise=True,
        surprise_from=1.0,
        current_scale=750.0,
    ),
    # the curious forward policy turns away from a wall it bumps (`curious_turns_away`), as the
    # non-reactive behaviour does, instead of pushing at it for the rest of its k-block
    "noise+signed+others+from1+turn": _SHIPPED,
    # the shipped cell with no load at all: what each claim's measure gives by chance
    "noise+signed+others+from1+turn+noload": {**_SHIPPED, "payload_kg": 0.0},
    "literal+from1+turn": {**_SHIPPED, "on_policy": False, "others": False},
    # the shipped cell with one reading changed at a time (item 4's table on the worlds' wall
    # contact of 2026-12-25: the rows above it were measured before it)
    "shipped+all-steps": {**_SHIPPED, "on_policy": False},
    "shipped+absZ": {**_SHIPPED, "unsigned": True, "draw": False},
    "shipped+pick-all": {**_SHIPPED, "others": False},
    "shipped+quiet": {**_SHIPPED, "noise": False},
}


def describe(cell) -> dict[str, str]:
    return {
        "Z steps": "ρ>0" if cell["on_policy"] else "all",
        "sign": "\\|Z\\|" if cell["unsigned"] else ("+draw" if cell["draw"] else "signed current"),
        "pick": "j≠i" if cell["others"] else "all",
        "noise": "on" if cell["noise"] else "off",
        "Z from": f"{cell['surprise_from']:g} min" if cell["surprise_from"] else "0",
        "range": f"{cell.get('current_scale', 1500.0):g} mA",
        "at a wall": "turn away" if cell.get("turn_away") else "push",
        "load": f"{cell.get('payload_kg', 2.3):g} kg",
    }


def configure(base: surprise.SurpriseConfig, cell) -> surprise.SurpriseConfig:
    agent = dataclasses.replace(
        base.agent,
        on_policy_surprise=cell["on_policy"],
        unsigned_surprise=cell["unsigned"],
        draw_cumulant=cell["draw"],
        pick_others=cell["others"],
        current_scale=cell.get("current_scale", 1500.0),
        curious_turns_away=cell.get("turn_away", False),
    )
    world = dataclasses.replace(base.world, sensor_noise=cell["noise"])
    run = dataclasses.replace(
        base.run,
        surprise_from_minutes=cell["surprise_from"],
        payload_kg=cell.get("payload_kg", base.run.payload_kg),
    )
    return dataclasses.replace(base, agent=agent, world=world, run=run)


def table(results: dict[str, dict], seeds: int) -> str:
    claims = list(sm.CLAIMS)
    head = ["cell", *describe(CELLS[next(iter(CELLS))]), *claims]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, result in results.items():
        d = describe(CELLS[name])
        marks = []
        for c in claims:
            got = result["claims"][c]
            marks.append(f"{got['holds_on']}/{got['seeds']}" + (" ✓" if got["reproduced"] else ""))
        lines.append("| " + " | ".join([name, *d.values(), *marks]) + " |")
    key = [
        "",
        f"Each cell: {seeds} seeds, a curious and a control run each; n/{seeds} is how many seeds",
        "the claim holds on, ✓ where that is ≥ 90 % (reproduced).",
        "Claims (surprise_metrics.CLAIMS):",
    ]
    key += [
        f"- `{c}`: {sm.CLAIMS[c][3]} ({sm.CLAIMS[c][0]} {sm.CLAIMS[c][1]} {sm.CLAIMS[c][2]:g})"
        for c in claims
    ]
    numbers = [
        "",
        "| cell | " + " | ".join(sm.HEADLINE) + " |",
        "|" + "---|" * (len(sm.HEADLINE) + 1),
    ]
    for name, result in results.items():
        m = result["metrics"]
        cells = [f"{m[k]['mean']:.3g} ± {m[k]['sd_over_seeds']:.2g}" for k in sm.HEADLINE]
        numbers.append("| " + " | ".join([name, *cells]) + " |")
    numbers.append("")
    numbers.append("Mean ± sd over seeds (ddof 1).")
    return "\n".join(lines + key + numbers) + "\n"


def rescore(run_dir: pathlib.Path) -> dict:
    """The metrics of a finished run from its saved time series and config.json, scored by the
    metrics as they are now (metrics.json rewritten)."""
    import numpy as np

    saved = json.loads((run_dir / "config.json").read_text())
    rc = surprise.RunConfig(**{k: v for k, v in saved["run"].items() if k != "seed"})
    schedule = sm.Schedule(
        curious_start=rc.curious_start,
        payload_start=rc.payload_start,
        total=rc.total,
        dt=rc.dt,
        tau=saved["agent"]["tau"],
        k=saved["agent"]["k"],
    )
    metrics = sm.compute_metrics(dict(np.load(run_dir / "timeseries.npz")), schedule)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "surprise_pen.toml"))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--cells", default=",".join(CELLS), help="comma-separated cell names")
    parser.add_argument("--out", default="runs/ablation")
    parser.add_argument("--markdown", default=None, help="write the table to this file")
    parser.add_argument(
        "--rescore",
        action="store_true",
        help="only score again the cells already run in --out (whatever config they ran)",
    )
    args = parser.parse_args(argv)
    names = [c for c in args.cells.split(",") if c]
    unknown = [c for c in names if c not in CELLS]
    if unknown:
        parser.error(f"unknown cells {unknown}; allowed: {list(CELLS)}")
    base = surprise.load_config(args.config)
    out = pathlib.Path(args.out)
    results = {}
    for name in names:
        run_dir = out / name
        saved = run_dir / "metrics.json"
        config = configure(base, CELLS[name])
        resolved = json.loads(json.dumps({"seeds": args.seeds, **dataclasses.asdict(config)}))
        done = (
            saved.exists()
            and (run_dir / "config.json").exists()
            and json.loads((run_dir / "config.json").read_text()) == resolved
        )
        started = time.perf_counter()
        if done or (args.rescore and (run_dir / "timeseries.npz").exists()):
            results[name] = rescore(run_dir)  # scored again with the metrics as they are now
        elif args.rescore:
            continue
        else:
            results[name] = surprise.run(
                config, run_dir, seeds=args.seeds, overwrite=True, progress=False
            )
        print(f"{name}: {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
        text = table(results, args.seeds)
        if args.markdown:
            pathlib.Path(args.markdown).write_text(
                "# Seed A: the paper's claims under each reading it leaves open\n\n"
                f"`python scripts/surprise_ablation.py --seeds {args.seeds}` on the shipped config "
                "with the keys of each cell changed.\n\n" + text
            )
    print(table(results, args.seeds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
