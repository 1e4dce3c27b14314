"""``python -m sb3_corridor.experiments grid SPEC.yml``: train, evaluate and report a grid.

Examples::

    python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation.yml --dry-run
    python -m sb3_corridor.experiments grid my_grid.yml --jobs 1            # this machine
    python -m sb3_corridor.experiments grid my_grid.yml --ray auto          # a Ray cluster
    python -m sb3_corridor.experiments grid my_grid.yml --ray local         # Ray, this machine

The spec (``grid.spec``) names methods x scenarios x training seeds x budgets
and the evaluation cells. The command

1. trains every run without a finished model (a killed run resumes from its last
   checkpoint; a run whose settings or training code changed is a new run, in its own
   folder: ``grid.plan``), ``--jobs`` at once here or as Ray tasks with ``--ray``;
   a failed run is reported with its log and the others go on;
2. evaluates every cell missing from the cell cache (``<out>/cells``, the cache of the
   paper's tables: ``results.cells``), every row of a column on the same episodes;
3. writes one report per scenario, ``<reports>/<name>-<scenario>.md`` + ``.json``.

Rerun the same command after an interruption: finished runs and cells are kept.
``--dry-run`` lists what would run and exits. The exit status is 1 when a run or a cell
failed (the reports still show the rest), 2 for a bad spec or flag.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from filelock import FileLock

from sb3_corridor.cli_args import add_allow_pickle, output_folder, positive_int
from sb3_corridor.sim.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    """The ``grid`` subcommand's arguments."""
    p = argparse.ArgumentParser(
        prog="python -m sb3_corridor.experiments grid",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", help="the grid's YAML spec (see sb3_corridor/experiments/specs/)")
    p.add_argument(
        "--dry-run", action="store_true", help="list runs, cells and reports; run nothing"
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=1,
        help="local backend: runs at once (each keeps n_envs cores busy) and evaluation "
        "worker processes (default 1)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run on Ray instead: 'auto' (the cluster of RAY_ADDRESS or `ray start`), "
        "HOST:PORT, ray://HOST:10001, or 'local' (a Ray instance of this machine); the "
        "spec's out folder must be one every node sees",
    )
    p.add_argument("--out", type=output_folder, help="replaces the spec's out folder")
    p.add_argument(
        "--reuse-older-code",
        action="store_true",
        help="keep runs finished with an older version of the training code (same "
        "settings) instead of training them again; their reports say so",
    )
    p.add_argument(
        "--train-only",
        action="store_true",
        help="train the runs without a finished model and stop: no cells, no reports (a "
        "later command without it evaluates, e.g. from another checkout)",
    )
    add_allow_pickle(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _hms(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class RunProgress:
    """Runs done / running / left with an ETA, as a progress bar (``progress.progress_bar``)
    and one line per event (a log file shows what finished when)."""

    def __init__(self, jobs: list, done: int, slots: int, rate: float | None, enabled: bool):
        from sb3_corridor.progress import progress_bar

        self.jobs, self.slots, self.rate = jobs, max(slots, 1), rate
        self.started: dict[str, float] = {}
        self.failed = 0
        self.bar = progress_bar(
            total=len(jobs),
            initial=done,
            desc="runs done",
            unit="run",
            enabled=enabled,
            bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| {elapsed}{postfix}",
        )

    def eta(self, left: list, running: list) -> float | None:
        """Seconds until the last run ends: the remaining agent-steps at the measured
        seconds per agent-step, spread over the runs that can go at once."""
        if self.rate is None:
            return None
        work = sum(j.budget * self.rate for j in left)
        for job in running:
            elapsed = time.monotonic() - self.started.get(job.id, time.monotonic())
            work += max(job.budget * self.rate - elapsed, 0.0)
        width = min(self.slots, max(len(left) + len(running), 1))
        return work / width

    def update(self, done: int, running: list, left: list) -> None:
        self.bar.set_postfix_str(
            f"running {len(running)}, left {len(left)}, failed {self.failed}, "
            f"ETA {_hms(self.eta(left, running))}",
            refresh=False,
        )
        self.bar.update(done - self.bar.n)  # redraws at most every mininterval (log files)

    def note(self, text: str) -> None:
        self.bar.write(text)
        sys.stdout.flush()

    def close(self) -> None:
        self.bar.close()


def train_missing(jobs: list, backend: Any, args: argparse.Namespace, model: str) -> list[str]:
    """Train the runs without a finished model; returns the failures, one line each."""
    from sb3_corridor.grid.plan import run_status, seconds_per_step

    states = {job.id: run_status(job, model) for job in jobs}
    done = sum(s == "done" for s, _ in states.values())
    busy = [j for j in jobs if states[j.id][0] == "running"]
    for job in busy:
        print(f"{job.id}: running in another process ({states[job.id][1]}); not started again")
    left = [j for j in jobs if states[j.id][0] not in ("done", "running")]
    failures: list[str] = []
    if not left:
        return failures
    slots = backend.run_slots(max(j.cpus for j in left))
    progress = RunProgress(jobs, done, slots, seconds_per_step(jobs), not args.no_progress)
    try:
        while left or backend.running():
            while left and backend.can_submit():
                job = left.pop(0)
                state, detail = states[job.id]
                progress.started[job.id] = time.monotonic()
                backend.submit(job)
                verb = f"resuming ({detail})" if state == "resume" else "started"
                progress.note(f"{job.id}: {verb} -> {job.run_dir} (log {job.log})")
                progress.update(done, backend.running(), left)
            for job, result in backend.wait(2.0):
                if result.get("status") == "done":
                    done += 1
                    wall = result.get("wall_s")
                    progress.note(f"{job.id}: done in {_hms(wall)}")
                    progress.rate = seconds_per_step(jobs) or progress.rate
                else:
                    progress.failed += 1
                    line = f"{job.id}: FAILED: {result.get('error', '')} (log {job.log})"
                    failures.append(line)
                    progress.note(line)
            progress.update(done, backend.running(), left)
    finally:
        progress.close()
    return failures


def evaluate_missing(
    spec: Any, jobs: list, backend: Any, args: argparse.Namespace, seeds: list[int], cols: list
) -> tuple[dict, list[str]]:
    """Evaluate every cell not in the cache; returns ``{(scenario, rate, policy): result}``
    and the failures."""
    from sb3_corridor.progress import progress_bar
    from sb3_corridor.results.cells import CellCache, cell_key

    cache = CellCache(spec.out)
    results: dict[tuple[str, float, str], dict[str, Any]] = {}
    missing: list[tuple[str, Any]] = []
    where: dict[tuple[str, int], tuple[str, float, str]] = {}
    keys: dict[tuple[str, int], str] = {}
    for scenario, rate, config in cols:
        for policy in _policies(spec, jobs, scenario.key):
            key = cell_key(policy, config, seeds)
            hit = cache.get(key)
            if hit is not None:
                results[(scenario.key, rate, policy)] = hit
            else:
                missing.append((policy, config))
                where[(policy, id(config))] = (scenario.key, rate, policy)
                keys[(policy, id(config))] = key
    failures: list[str] = []
    if not missing:
        return results, failures
    bar = progress_bar(total=len(missing), desc="cells", unit="cell", enabled=not args.no_progress)
    try:
        for (policy, config), result in backend.evaluate(missing, seeds, args.allow_pickle):
            scen, rate, _ = where[(policy, id(config))]
            if isinstance(result, Exception):
                first = (str(result).strip().splitlines() or [type(result).__name__])[0]
                failures.append(f"cell {policy} on {scen} at {rate:.0%} CV: FAILED: {first}")
                bar.write(failures[-1])
            else:
                cache.put(keys[(policy, id(config))], result)
                results[(scen, rate, policy)] = result
            bar.update()
    finally:
        bar.close()
    return results, failures


def _policies(spec: Any, jobs: list, scenario: str) -> list[str]:
    """The rows of a scenario's columns: the baselines, then every trained model."""
    which = spec.evaluation.model
    models = [str(j.model(which)) for j in jobs if scenario in j.columns and j.reported(which)]
    return [*spec.evaluation.baselines, *models]


def build_tables(spec: Any, jobs: list, results: dict, cols: list, argv: list[str]) -> list[dict]:
    """One report table per scenario from the cell results (``grid_report.render``)."""
    from sb3_corridor.grid.plan import TRAIN_CODE
    from sb3_corridor.grid.report import add_delay_removed, column_key, row_key
    from sb3_corridor.results.cells import RULE, code_version, pooled, vs_reference
    from sb3_corridor.results.report import provenance

    meta = provenance(argv)
    current = code_version(TRAIN_CODE)
    tables = []
    for scenario in spec.scenarios:
        scol = [(rate, config) for s, rate, config in cols if s.key == scenario.key]
        rows: dict[str, dict[str, Any]] = {b: {} for b in spec.evaluation.baselines}
        budgets, runs, labels, models, missing, older = {}, {}, {}, {}, [], []
        for method in spec.methods:
            several = len(method.budgets) > 1
            for budget in method.budgets:
                key = row_key(method.key, budget, several)
                rows[key], budgets[key] = {}, budget
                labels[key] = method.label + (f", {budget:.2g} steps" if several else "")
                mine = [
                    j
                    for j in jobs
                    if scenario.key in j.columns and j.method == method.key and j.budget == budget
                ]
                have = [j for j in mine if j.reported(spec.evaluation.model)]
                missing += [f"{j.id} (log {j.log})" for j in mine if j not in have]
                older += [f"{j.id} (code {j.code})" for j in have if j.code != current]
                runs[key] = len(have)
                models[key] = [str(j.model(spec.evaluation.model)) for j in have]
                for rate, _ in scol:
                    found = [
                        results.get((scenario.key, rate, str(j.model(spec.evaluation.model))))
                        for j in have
                    ]
                    found = [r for r in found if r is not None]
                    if found:
                        cell = rows[key][column_key(rate)] = pooled(found)
                        rule = results.get((scenario.key, rate, RULE))
                        if rule is not None:
                            cell["vs_rule"] = vs_reference(found, rule)
        for baseline in spec.evaluation.baselines:
            for rate, _ in scol:
                hit = results.get((scenario.key, rate, baseline))
                if hit is not None:
                    rows[baseline][column_key(rate)] = pooled([hit])
        for rate, _ in scol:
            if all(column_key(rate) in rows[b] for b in ("empty", "nocontrol")):
                add_delay_removed(rows, column_key(rate))
        tables.append(
            {
                "name": f"{spec.name}-{scenario.key}",
                "title": f"Grid {spec.name}: {scenario.key}",
                "paper": f"grid {Path(spec.source).name}",
                "scenario": scenario.key,
                "env": {
                    "scenario": scenario.scenario,
                    **scenario.env_kwargs,
                    **spec.evaluation.env_kwargs,
                },
                "episodes": spec.evaluation.episodes,
                "seed": spec.evaluation.seed,
                "columns": [
                    {"key": column_key(r), "label": f"{r:.0%} CV", "env": {"cv_rate": r}}
                    for r, _ in scol
                ],
                "rows": rows,
                "labels": labels,
                "budgets": budgets,
                "runs": runs,
                "missing": missing,
                "older_code": older,
                "models": models,
                "meta": meta,
            }
        )
    return tables


def dry_run(spec: Any, jobs: list, cols: list, seeds: list[int]) -> None:
    """Print what the grid would train, evaluate and write."""
    from sb3_corridor.grid.plan import TRAIN_CODE, core_hours, run_status, seconds_per_step
    from sb3_corridor.results.cells import CellCache, cell_key, code_version

    states = [(job, *run_status(job, spec.evaluation.model)) for job in jobs]
    current = code_version(TRAIN_CODE)
    states = [
        (j, s, f"{d} older code {j.code}".strip() if j.code != current else d) for j, s, d in states
    ]
    counts: dict[str, int] = {}
    for _, state, _ in states:
        counts[state] = counts.get(state, 0) + 1
    print(
        f"grid {spec.name}: {len(jobs)} runs ("
        + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        + f"); out {spec.out}"
    )
    for job, state, detail in states:
        steps = f"{job.budget:.3g} steps, {job.cpus} cpu"
        print(
            f"  {state:8s} {job.id}  [{steps}]  {job.run_dir}" + (f"  {detail}" if detail else "")
        )
    finished, hours = core_hours(jobs)
    if finished:
        rate = seconds_per_step(jobs)
        left = sum(j.budget * j.cpus for j, s, _ in states if s != "done") * (rate or 0) / 3600
        print(
            f"measured: {finished} runs took {hours:.2f} core-hours (wall x cores); the "
            f"{len(jobs) - finished} others ~{left:.1f} core-hours at their rate"
        )
    cache = CellCache(spec.out)
    cached = waiting = todo = 0
    for scenario, _, config in cols:
        for policy in spec.evaluation.baselines:
            if cache.get(cell_key(policy, config, seeds)) is not None:
                cached += 1
            else:
                todo += 1
        for job in (j for j in jobs if scenario.key in j.columns):
            model = job.model(spec.evaluation.model)
            if not model.exists():
                waiting += 1
            elif cache.get(cell_key(str(model), config, seeds)) is not None:
                cached += 1
            else:
                todo += 1
    print(
        f"cells: {len(cols)} columns x (baselines + models), {spec.evaluation.episodes} "
        f"episodes each: {cached} cached, {todo} to evaluate, {waiting} after training"
    )
    for scenario in spec.scenarios:
        print(f"report: {spec.reports / f'{spec.name}-{scenario.key}.md'}")


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def run(argv: list[str]) -> int:
    """Parse, validate, then train / evaluate / report; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from sb3_corridor.threads import ThreadConfigError, configure

    try:  # before torch is imported: this process only schedules and evaluates
        configure(share=args.jobs)
    except ThreadConfigError as err:
        parser.error(str(err))
    from sb3_corridor.evaluation.stats import episode_seeds
    from sb3_corridor.grid.plan import columns, resolve_runs
    from sb3_corridor.grid.spec import load_spec

    try:
        spec = load_spec(args.spec, args.out)
        cols = columns(spec)
        jobs = resolve_runs(spec, reuse_older_code=args.reuse_older_code)
    except ConfigError as err:
        parser.error(f"{args.spec}: {err}")
    seeds = episode_seeds(spec.evaluation.seed, spec.evaluation.episodes)
    if args.dry_run:
        dry_run(spec, jobs, cols, seeds)
        return 0
    for folder in (spec.out, spec.reports):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            parser.error(f"out: cannot create {str(folder)!r}: {err.strerror or err}")
    lock = hold_folder(spec.out, spec.source)
    if isinstance(lock, str):
        print(lock, file=sys.stderr)
        return 1
    try:
        return _run_locked(spec, jobs, cols, seeds, args, parser, argv)
    finally:
        lock.release()


def hold_folder(out: Path, source: str) -> FileLock | str:
    """Claim a grid's out folder for this process (its runs, logs and cell cache):
    a ``filelock`` lock (an ``flock``: the kernel drops it when the holder dies, so a
    killed grid never leaves it stale) plus ``grid.owner`` naming the holder. Returns the
    held lock, or the one line that says who holds it (a second grid on the folder would
    train the same run folders)."""
    import json
    import os

    from filelock import FileLock, Timeout

    lock, owner = FileLock(out / "grid.lock"), out / "grid.owner"
    try:
        lock.acquire(timeout=0)
    except Timeout:
        try:
            who = json.loads(owner.read_text())
            by = f"grid {who['spec']} (pid {who['pid']}, since {who['since']})"
        except (OSError, ValueError, KeyError):
            by = "another grid"
        return (f"out: {out} is in use by {by}; wait for it to end, or give this grid "
                "another --out")  # fmt: skip
    since = time.strftime("%Y-%m-%d %H:%M:%S")
    owner.write_text(json.dumps({"pid": os.getpid(), "spec": source, "since": since}))
    return lock


def _run_locked(
    spec: Any, jobs: list, cols: list, seeds: list[int], args: argparse.Namespace,
    parser: argparse.ArgumentParser, argv: list[str],
) -> int:  # fmt: skip
    """Train, evaluate and report, holding the out folder (``run``)."""
    if args.ray:
        from sb3_corridor.grid.backends import RayBackend

        try:
            backend: Any = RayBackend(args.ray)
        except (ImportError, ConnectionError, ValueError, RuntimeError) as err:
            parser.error(f"--ray: {err}")
    else:
        from sb3_corridor.grid.backends import LocalBackend

        backend = LocalBackend(args.jobs)
    print(
        f"grid {spec.name}: {len(jobs)} runs on {backend.name} ({backend.slots} "
        f"{'runs at once' if backend.name == 'local' else 'CPUs'}), "
        f"out {spec.out}",
        flush=True,
    )
    # SIGTERM (a scheduler's kill, `timeout`) stops like Ctrl-C: workers are stopped and
    # the next command resumes them from their checkpoints
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        failures = train_missing(jobs, backend, args, spec.evaluation.model)
        failed_cells: list[str] = []
        if not args.train_only:
            results, failed_cells = evaluate_missing(spec, jobs, backend, args, seeds, cols)
    except KeyboardInterrupt:
        backend.close()
        print("interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    from sb3_corridor.grid.report import write

    if not args.train_only:
        for table in build_tables(spec, jobs, results, cols, ["grid", *argv]):
            md, _ = write(table, spec.reports)
            print(f"wrote {md}")
    failures += failed_cells
    if failures:
        print(f"{len(failures)} failure(s):", *failures, sep="\n  ")
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_corridor.experiments grid``."""
    return run(sys.argv[1:] if argv is None else argv)
