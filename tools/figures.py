"""Regenerate every figure README.md quotes, each stamped with the commit it was measured at.

    python tools/figures.py --tests            # test counts + the fast tier's time (~1 min)
    python tools/figures.py --tests --full     # + the whole suite's time (~20 min)
    python tools/figures.py --tests --counts   # the counts only (a busy machine's times lie)
    python tools/figures.py --run              # `make run` on a fresh clone of HEAD (~18 min)
    python tools/figures.py --render           # README's marked figures from docs/figures.json
    python tools/figures.py --all              # all of the above, then --render
    python tools/figures.py --check            # CI: README's test count = what pytest collects

Measurements go to ``docs/figures.json`` (value, commit, date, machine, command of each);
``--render`` writes them into README.md between ``<!-- figure:KEY -->`` and
``<!-- /figure -->`` markers, and the headline table from ``reports/benchmark.json`` (its
own command and commit: ``python -m sb3_corridor.experiments benchmark ...``), so that no
figure in README is typed by hand. ``--run`` also copies the run's episode pictures to
``plots/quick-start/``. A figure older than HEAD says its commit; ``--render`` adds whether
the code it depends on changed since (``git diff --quiet COMMIT -- PATHS``).

Written by hand because no library regenerates a README from a project's own measurements;
it only runs the project's commands and reads their JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures.json"
README = ROOT / "README.md"
BENCHMARK = ROOT / "reports" / "benchmark.json"
QUICK_START = ROOT / "plots" / "quick-start"
# the code a measured number depends on: a figure whose commit differs from HEAD only
# outside these paths still describes HEAD
CODE = ["sb3_corridor", "setup.cfg", "Makefile", "constraints.txt"]
RUN_POLICIES = ("best_model.zip", "heuristic", "yield-always", "throttle")
MARKER = re.compile(r"(<!-- figure:(?P<key>[\w.-]+) -->)(?P<body>.*?)(<!-- /figure -->)", re.S)


def git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(
        ["git", *args], cwd=cwd, capture_output=True, text=True, check=True
    ).stdout.strip()


def stamp(command: str, commit: str | None = None) -> dict[str, Any]:
    """Where and when a figure was measured: ``commit`` (a clone's), else HEAD and whether
    the tree was dirty."""
    dirty = commit is None and bool(git("status", "--porcelain", "--untracked-files=no"))
    return {
        "commit": commit or git("rev-parse", "--short", "HEAD"),
        "dirty": dirty,
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "command": command,
    }


def load() -> dict[str, Any]:
    return json.loads(FIGURES.read_text()) if FIGURES.exists() else {}


def save(figures: dict[str, Any]) -> None:
    FIGURES.write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")


def collected(*marks: str) -> int:
    """How many tests pytest collects (``marks``: a ``-m`` expression)."""
    cmd = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"]
    cmd += ["-m", marks[0]] if marks else []
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False).stdout
    found = re.search(r"(\d+)(?:/\d+)? tests? (?:collected|selected)", out)
    if not found:
        raise SystemExit(f"figures: pytest collected nothing ({out.strip()[-300:]})")
    return int(found.group(1))


def timed(cmd: list[str], cwd: Path = ROOT, log: Path | None = None) -> float:
    """Wall seconds of ``cmd``; its output goes to ``log`` (and stops the tool on failure)."""
    start = time.monotonic()
    with open(log or os.devnull, "w") as out:
        res = subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, check=False)
    if res.returncode != 0:
        raise SystemExit(f"figures: {' '.join(cmd)} failed (exit {res.returncode}; log: {log})")
    return time.monotonic() - start


def measure_tests(figures: dict[str, Any], full: bool, timed_too: bool = True) -> None:
    py = sys.executable
    figures["tests.count"] = {"value": collected(), **stamp("pytest --collect-only -q")}
    figures["tests.fast_count"] = {
        "value": collected("not slow"),
        **stamp('pytest --collect-only -q -m "not slow"'),
    }
    if not timed_too:
        return
    print("figures: timing the fast tier", flush=True)
    seconds = timed([py, "-m", "pytest", "-q", "-m", "not slow", "-p", "no:cacheprovider"])
    figures["tests.fast_seconds"] = {"value": round(seconds), **stamp("make test-fast")}
    if full:
        print("figures: timing the whole suite (about 20 min)", flush=True)
        log = Path(tempfile.gettempdir()) / "figures-make-test.log"
        seconds = timed([py, "-m", "pytest", "-q", "-p", "no:cacheprovider"], log=log)
        figures["tests.full_minutes"] = {"value": round(seconds / 60), **stamp("make test")}


def delay_shares(results: list[dict[str, Any]]) -> dict[str, float]:
    """Delay removed per policy label of one ``evaluate --json`` file."""
    by = {Path(r["policy"]).name: r["t_emv"]["mean"] for r in results}
    base, floor = by["nocontrol"], by["empty"]
    return {k: round(100 * (base - v) / (base - floor)) for k, v in by.items()}


def measure_run(figures: dict[str, Any]) -> None:
    """``make run`` on a fresh clone of HEAD (the install included), as a new user does."""
    with tempfile.TemporaryDirectory(prefix="figures-run-") as tmp:
        clone = Path(tmp) / "clone"
        git("clone", "--quiet", "--no-hardlinks", str(ROOT), str(clone))
        commit = git("rev-parse", "--short", "HEAD", cwd=clone)
        log = ROOT / "logs" / "figures-make-run.log"
        log.parent.mkdir(exist_ok=True)
        print(f"figures: make run on a fresh clone of {commit} "
              f"(about 18 min; follow it with tail -f {log})", flush=True)  # fmt: skip
        seconds = timed(["make", "run"], cwd=clone, log=log)
        run = sorted((clone / "logs" / "mappo").glob("congested-quick_*"))[-1]
        shares = {}
        for rate in ("0.67", "1.0"):
            results = json.loads((run / f"eval_cv{rate}.json").read_text())
            shares[rate] = {k: v for k, v in delay_shares(results).items() if k in RUN_POLICIES}
            episodes = results[0]["episodes"]
        QUICK_START.mkdir(parents=True, exist_ok=True)
        for name in ("road.png", "lateral.png"):
            shutil.copy(run / "episode" / name, QUICK_START / name)
        # the run's own files (not its weights), to read what it learned later
        kept = ROOT / "logs" / "figures-make-run"
        shutil.rmtree(kept, ignore_errors=True)
        shutil.copytree(run, kept, ignore=shutil.ignore_patterns("checkpoints", "tb"))
    figures["run"] = {
        "value": {"minutes": round(seconds / 60, 1), "removed": shares, "episodes": episodes},
        **stamp("make run   # on a fresh clone, the install included", commit),
    }


def current(entry: dict[str, Any]) -> str:
    """``"at abc123"``, and whether the code changed since where it is older than HEAD."""
    commit = entry["commit"] + ("+" if entry.get("dirty") else "")
    if entry["commit"] == git("rev-parse", "--short", "HEAD"):
        return f"at {commit}"
    same = subprocess.run(
        ["git", "diff", "--quiet", entry["commit"], "HEAD", "--", *CODE], cwd=ROOT, check=False
    ).returncode == 0  # fmt: skip
    return f"at {commit}" + (", code unchanged since" if same else ", code changed since")


def render_figure(key: str, figures: dict[str, Any]) -> str:
    """The README text of figure ``key``."""
    if key == "headline":
        return headline_table()
    entry = figures[key]
    value = entry["value"]
    if key == "run":
        r67, r100 = value["removed"]["0.67"], value["removed"]["1.0"]
        return (
            f"{value['minutes']} min on a fresh clone {current(entry)} ({entry['machine']}, "
            f"the install included); its model (seed 0) removed {r67['best_model.zip']} % of "
            f"the avoidable delay at 67 % CV and {r100['best_model.zip']} % at 100 % CV, the "
            f"rule `heuristic` {r67['heuristic']} % and {r100['heuristic']} %, `yield-always` "
            f"{r67['yield-always']} % and {r100['yield-always']} %, `throttle` "
            f"{r67['throttle']} % and {r100['throttle']} % ({value['episodes']} held-out "
            "episodes per cell, seed 1)"
        )
    if key == "tests.full_minutes":
        return f"about {value} min on 2 cores {current(entry)}"
    if key == "tests.fast_seconds":
        return f"{value} s {current(entry)}"
    return str(value)


def _removed(column: dict[str, Any]) -> dict[str, float]:
    t = {r["policy"]: r["t_emv"]["mean"] for r in column["rows"]}
    base, floor = t["nocontrol"], t["empty"]
    return {k: 100 * (base - v) / (base - floor) for k, v in t.items()}


def headline_table() -> str:
    """README's headline table from reports/benchmark.json: delay removed on congested and
    paper at 33 / 67 / 100 % CV (the benchmark's own command and commit under it)."""
    data = json.loads(BENCHMARK.read_text())
    sections = {"congested": "congested", "paper": "paper (9-12 vehicles)"}
    labels = ("33% CV", "67% CV", "100% CV")
    cols = {
        (name, c["label"]): _removed(c)
        for c in data["columns"]
        for name, section in sections.items()
        if c["section"] == section and c["label"] in labels
    }
    rows = [
        ("siren", "`siren`: no CV control, drivers may react to the siren"),
        ("bluelight", "`bluelight`: SUMO's own rescue lane (bluelight device)"),
        ("throttle", "`throttle`: sentinel, every CV at full acceleration"),
        ("heuristic", "`heuristic`: the rule rescue lane / move over"),
        ("yield-always", "`yield-always`: sentinel, every CV at the rule's rescue-lane edge"),
        ("pretrained:congested-hier-gat", "GNN-MAPPO, `pretrained:congested-hier-gat`"),
    ]
    head = "| policy | congested 33 % CV | 67 % | 100 % | paper 33 % CV | 67 % | 100 % |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for key, label in rows:
        cells = []
        for name in sections:
            for lab in labels:
                v = cols.get((name, lab), {}).get(key)
                cells.append("" if v is None else f"{v:.0f} %")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    meta = data["meta"]
    lines += [
        "",
        f"(`{meta['command']}`, {data['episodes']} episodes per cell, "
        f"{current({'commit': meta['commit'], 'dirty': meta.get('dirty')})}, {meta['date']}.)",
    ]
    return "\n".join(lines)


def render(figures: dict[str, Any]) -> None:
    text = README.read_text()

    def sub(match: re.Match) -> str:
        key = match.group("key")
        if key != "headline" and key not in figures:
            print(f"figures: {key!r} not measured yet (docs/figures.json); left as it is")
            return match.group(0)
        body = render_figure(key, figures)
        if "\n" in body:
            body = f"\n{body}\n"
        return f"{match.group(1)}{body}{match.group(4)}"

    README.write_text(MARKER.sub(sub, text))
    print(f"figures: rendered {len(MARKER.findall(text))} figures into {README.name}")


def check() -> int:
    """README's test count is what pytest collects now (CI)."""
    found = {m.group("key"): m.group("body") for m in MARKER.finditer(README.read_text())}
    if "tests.count" not in found:
        print("figures: README has no <!-- figure:tests.count --> marker", file=sys.stderr)
        return 1
    now = collected()
    if found["tests.count"].strip() != str(now):
        print(
            f"figures: README says {found['tests.count'].strip()} tests, pytest collects {now}; "
            "run python tools/figures.py --tests --render",
            file=sys.stderr,
        )
        return 1
    print(f"figures: README's test count ({now}) is what pytest collects")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tests", action="store_true", help="test counts and the fast tier's time")
    p.add_argument("--full", action="store_true", help="with --tests: the whole suite's time")
    p.add_argument("--counts", action="store_true", help="with --tests: the counts, no times")
    p.add_argument("--run", action="store_true", help="make run on a fresh clone of HEAD")
    p.add_argument("--render", action="store_true", help="write the figures into README.md")
    p.add_argument("--all", action="store_true", help="--tests --full --run --render")
    p.add_argument("--check", action="store_true", help="README's test count is pytest's")
    args = p.parse_args(argv)
    if args.check:
        return check()
    if not any((args.tests, args.run, args.render, args.all)):
        p.error("nothing to do: give --tests, --run, --render, --all or --check")
    figures = load()
    if args.tests or args.all:
        measure_tests(figures, args.full or args.all, timed_too=not args.counts)
        save(figures)
    if args.run or args.all:
        measure_run(figures)
        save(figures)
    if args.render or args.all:
        render(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
