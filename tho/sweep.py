"""`tho sweep`: run a list or grid of trials, each as its own process and run directory.

A sweep file::

    name: ablations
    trials:                       # explicit trials: a recipe (relative to this file) + overrides
      - {name: full,    recipe: ../full.yaml}
      - {name: wo_scat, recipe: ../ablations/wo_scat.yaml,
         demo_overrides: [model.spatial.heads=4]}   # extra overrides at demo scale only
    grid:                         # optional: every trial x every combination of these overrides
      seed: [1, 2]
    overrides: []                 # applied to every trial
    demo:                         # `--demo`: the same trials at demo scale on the synthetic world
      base: ../demo.yaml          # each trial's own keys (its delta over its base) go on top
      overrides: []
    table:                        # layout of ablation_table.md (rows = trial names, like the paper)
      - {title: "Table 2: SCAT", rows: [wo_scat, w_or, full], columns: [cd_h, cd_o, cd_c, v2v]}

Every trial runs ``tho fit`` then ``tho test --ckpt best`` (``last`` when the trial never
validated) in ``OUT/<trial>``. A killed sweep is
resumed by running the same command: finished trials (with ``test/results.json``) are skipped, a
trial killed during training continues from its ``last.ckpt``. Afterwards the test results are
collected into ``ablation_table.md`` / ``.csv`` and a bar chart ``ablation_table.png``.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .config import ConfigError, yaml_load
from .run import atomic_write_text

METRIC_LABELS = {"cd_h": "CD_h", "cd_o": "CD_o", "cd_c": "CD_c", "v2v": "V2V", "acc_h": "Acc_h", "acc_o": "Acc_o"}
ALL_METRICS = list(METRIC_LABELS)


@dataclass
class Trial:
    name: str
    recipe: Path
    overrides: list[str] = field(default_factory=list)


def _read(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"sweep file not found: {path}")
    data = yaml_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a sweep file must be a mapping")
    unknown = set(data) - {"name", "trials", "grid", "overrides", "demo", "table"}
    if unknown:
        raise ConfigError(f"{path}: unknown sweep keys {sorted(unknown)}; valid: name, trials, grid, overrides, demo, table")
    return data


def _demo_recipe(trial_recipe: Path, demo_base: Path, work: Path) -> Path:
    """A recipe = demo base + the trial recipe's own keys (its delta over its own base).

    A trial whose recipe is the demo base's own base (``full.yaml`` for ``demo.yaml``) has no
    delta: at demo scale it is the demo base itself.
    """
    base_of_demo = (yaml_load(demo_base.read_text()) or {}).get("base") or []
    base_of_demo = [base_of_demo] if isinstance(base_of_demo, str) else list(base_of_demo)
    if trial_recipe.resolve() in {(demo_base.parent / b).resolve() for b in base_of_demo}:
        delta = {}
    else:
        delta = yaml_load(trial_recipe.read_text()) or {}
    # the trial's own keys are its ablation; where it runs (run dir) is the sweep's business
    delta.pop("base", None)
    delta.pop("run", None)
    out = work / f"{trial_recipe.stem}.demo.yaml"
    atomic_write_text(out, yaml.safe_dump({"base": str(demo_base.resolve()), **delta}, sort_keys=False))
    return out


def expand(path: Path, *, demo: bool, extra: list[str], work: Path) -> list[Trial]:
    spec = _read(path)
    here = path.parent
    trials_spec = spec.get("trials") or []
    if not trials_spec:
        raise ConfigError(f"{path}: 'trials' must list at least one {{name, recipe}}")
    common = list(spec.get("overrides") or [])
    demo_spec = spec.get("demo") or {}
    if demo and not demo_spec.get("base"):
        raise ConfigError(f"{path}: --demo needs a 'demo: {{base: RECIPE}}' section")
    grid = spec.get("grid") or {}
    combos = [dict(zip(grid, vals)) for vals in itertools.product(*grid.values())] if grid else [{}]
    out: list[Trial] = []
    for t in trials_spec:
        if not isinstance(t, dict) or "name" not in t or "recipe" not in t:
            raise ConfigError(f"{path}: each trial needs 'name' and 'recipe', got {t!r}")
        recipe = (here / t["recipe"]).resolve()
        if not recipe.is_file():
            raise ConfigError(f"{path}: trial {t['name']!r}: recipe {recipe} does not exist")
        if demo:
            work.mkdir(parents=True, exist_ok=True)
            recipe = _demo_recipe(recipe, (here / demo_spec["base"]).resolve(), work)
        for combo in combos:
            suffix = "".join(f"__{k.split('.')[-1]}={v}" for k, v in combo.items())
            ov = common + list(t.get("overrides") or [])
            if demo:
                ov += list(demo_spec.get("overrides") or []) + list(t.get("demo_overrides") or [])
            ov += [f"{k}={v}" for k, v in combo.items()] + list(extra)
            out.append(Trial(f"{t['name']}{suffix}", recipe, ov))
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: trial names are not unique: {names}")
    return out


def _results(run_dir: Path) -> dict | None:
    p = run_dir / "test" / "results.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError:
        return None


def _trial_cmds(trial: Trial, run_dir: Path) -> list[list[str]]:
    tho = [sys.executable, "-m", "tho.cli"]
    if (run_dir / "checkpoints" / "last.ckpt").is_file() and (run_dir / "config.yaml").is_file():
        fit = [*tho, "fit", str(run_dir), "--ckpt", "last"]  # killed mid-training: continue
    else:
        fit = [*tho, "fit", str(trial.recipe), f"run.dir={run_dir}", *trial.overrides]
    return [fit, [*tho, "test", str(run_dir), "--ckpt", BEST_OR_LAST]]


BEST_OR_LAST = "@best-or-last@"  # resolved when the test starts: best.ckpt, or last.ckpt without validation


def _resolve(cmd: list[str], run_dir: Path) -> list[str]:
    ckpt = "best" if (run_dir / "checkpoints" / "best.ckpt").is_file() else "last"
    return [ckpt if a == BEST_OR_LAST else a for a in cmd]


def run_sweep(path: Path, out: Path, *, max_parallel: int = 1, demo: bool = False, extra: list[str] = (),
              dry_run: bool = False) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    trials = expand(path, demo=demo, extra=list(extra), work=out / "_recipes")
    todo = [t for t in trials if _results(out / t.name) is None]
    for t in trials:
        state = "done, skipped" if t not in todo else "to run"
        print(f"[sweep] {t.name}: {state}")
    if dry_run:
        return out
    running: dict[str, tuple[subprocess.Popen, list[list[str]], object]] = {}
    queue = list(todo)
    failed: list[str] = []
    start = time.time()
    env = dict(os.environ, THO_NO_PROGRESS="1")
    if max_parallel > 1 and "OMP_NUM_THREADS" not in env:
        # parallel trials share the cores instead of each taking all of them (oversubscription)
        env["OMP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // max_parallel))

    def launch(t: Trial, cmds: list[list[str]]) -> None:
        run_dir = out / t.name
        run_dir.mkdir(parents=True, exist_ok=True)
        log = open(run_dir / "sweep.log", "a")
        log.write(f"$ {' '.join(cmds[0])}\n")
        log.flush()
        running[t.name] = (subprocess.Popen(cmds[0], stdout=log, stderr=subprocess.STDOUT, env=env), cmds[1:], log)

    while queue or running:
        while queue and len(running) < max_parallel:
            t = queue.pop(0)
            print(f"[sweep] start {t.name}")
            launch(t, _trial_cmds(t, out / t.name))
        time.sleep(0.5)
        for name in list(running):
            proc, rest, log = running[name]
            if proc.poll() is None:
                continue
            if proc.returncode != 0:
                log.close()
                del running[name]
                failed.append(name)
                print(f"[sweep] {name} FAILED (exit {proc.returncode}); see {out / name / 'sweep.log'}")
                continue
            if rest:
                cmd = _resolve(rest[0], out / name)
                log.write(f"$ {' '.join(cmd)}\n")
                log.flush()
                running[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), rest[1:], log)
            else:
                log.close()
                del running[name]
                print(f"[sweep] {name} done ({time.time() - start:.0f} s since sweep start)")
    collect(path, out, trials)
    if failed:
        raise SystemExit(f"[sweep] {len(failed)} trial(s) failed: {', '.join(failed)} (rerun to retry them)")
    return out


def collect(path: Path, out: Path, trials: list[Trial] | None = None) -> str:
    """Write ablation_table.md / .csv / .png from the trials' test results."""
    spec = _read(path)
    names = [t.name for t in trials] if trials else [str(t["name"]) for t in spec.get("trials", [])]
    results = {n: r["summary"] for n in names if (r := _results(out / n))}
    tables = spec.get("table") or [{"title": spec.get("name", "sweep"), "rows": names, "columns": ALL_METRICS}]
    md = io.StringIO()
    rows_csv = []
    for tab in tables:
        cols = tab.get("columns", ALL_METRICS)
        md.write(f"### {tab.get('title', '')}\n\n| | " + " | ".join(f"{METRIC_LABELS.get(c, c)} ↓" for c in cols) + " |\n")
        md.write("|---" * (len(cols) + 1) + "|\n")
        for row in tab.get("rows", names):
            vals = results.get(row)
            cells = [f"{vals[c]:.2f}" if vals and c in vals else "–" for c in cols]
            md.write(f"| {row} | " + " | ".join(cells) + " |\n")
            rows_csv.append({"table": tab.get("title", ""), "trial": row, **{c: (vals or {}).get(c, "") for c in cols}})
        md.write("\n")
    text = md.getvalue()
    atomic_write_text(out / "ablation_table.md", text)
    buf = io.StringIO()
    fields = ["table", "trial", *ALL_METRICS]
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for r in rows_csv:
        w.writerow(r)
    atomic_write_text(out / "ablation_table.csv", buf.getvalue())
    _bar_chart(results, out / "ablation_table.png")
    print(text)
    return text


def _bar_chart(results: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if not results:
        return
    names = list(results)
    fig, axes = plt.subplots(1, len(ALL_METRICS), figsize=(3 * len(ALL_METRICS), 3.2))
    for ax, m in zip(axes, ALL_METRICS):
        vals = [results[n].get(m, np.nan) for n in names]
        ax.bar(range(len(names)), vals, color=plt.cm.tab10(np.arange(len(names)) % 10))
        ax.set_title(METRIC_LABELS[m] + (" (cm/frame²)" if m.startswith("acc") else " (cm)"), fontsize=9)
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
