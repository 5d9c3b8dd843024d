"""The ``jenga`` commands of the learning side: concepts, train, play, and their benchmarks.

Thin adapters over :mod:`jenga_core`: they read settings, open the trial database, record the
run, call the library and print figures (one JSON object with ``--json``).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli import BarMonitor, _emit_json, _positive_int, _prepare_gl, _progress, open_store, scratch_dir
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.experiments.evaluate import Evaluation


def _transitions(store: Any, runs: list[int] | None, samples: int | None) -> tuple[Any, list[int]]:
    from jenga_core.experiments.train import training_data
    from jenga_core.store.store import StoreError

    try:
        return training_data(store, tuple(runs) if runs else None, samples)
    except StoreError as exc:
        raise SystemExit(f"jenga: {exc}") from exc


def cmd_concepts(args: argparse.Namespace) -> int:
    import numpy as np

    from jenga_core.concepts.consistency import learn_concepts
    from jenga_core.concepts.features import feature_index
    from jenga_core.concepts.plot import plot_concepts

    store = open_store()
    data, runs = _transitions(store, args.runs, args.samples)
    chosen, report = learn_concepts(data.features(), data.push, seed=args.seed, repeats=args.repeats)
    out = args.plot or get_settings().data_dir / "figures" / "concepts.png"
    plot_concepts(chosen, data.features(), out)
    doc = {"runs": runs, "samples": len(data), "figure": str(out), **asdict(report)}
    doc["chosen"] = [
        {
            "concept": c.concept.label,
            "weight": c.weight,
            "motion": float(c.mean[feature_index("dq_x")]),
            "force": float(np.hypot(c.mean[feature_index("f_x")], c.mean[feature_index("f_y")])),
        }
        for c in chosen.clusters
    ]
    if args.json:
        _emit_json(doc)
        return 0
    print(f"concepts from {len(data)} samples of run(s) {runs}; {report.repeats} fits of 80 samples each")
    print(f"  all four concepts found in {report.complete} of {report.repeats}; clusters kept {report.clusters_kept}")
    print("  concept      found  motion mm/sample      force N            depth mm")
    for c in report.concepts:
        print(
            f"  {c.concept:<12} {c.found:>3}   {c.motion_mean * 1e3:6.3f} +/- {c.motion_sd * 1e3:5.3f}"
            f"   {c.force_mean:6.3f} +/- {c.force_sd:5.3f}   {c.depth_mean * 1e3:6.1f} +/- {c.depth_sd * 1e3:4.1f}"
        )
    print(f"  figure: {out}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from jenga_core.experiments.train import Training, TrainRequest
    from jenga_core.store.store import StoreError

    store = open_store()
    try:
        runs = tuple(args.runs) if args.runs else None
        request = TrainRequest(runs=runs, samples=args.samples, seed=args.seed, iterations=args.iterations)
        training = Training(store, request, get_settings().models_dir)
        run_id = training.open(code_version=code_version())
    except (ValueError, StoreError) as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    samples = len(training.data or ())
    print(f"run {run_id}: training HMA on {samples} samples of run(s) {training.runs}", file=sys.stderr)
    monitor = BarMonitor("training")
    try:
        model, report, folder = training.run(monitor)
    finally:
        monitor.close()
    if args.out is not None:
        model.save(args.out)
    doc = {"run_id": run_id, "model": str(folder), **asdict(report)}
    if args.out is not None:
        doc["copy"] = str(args.out)
    if args.json:
        _emit_json(doc)
        return 0
    print(f"run {run_id}: trained on {report.samples} samples ({report.pushes} pushes) -> {folder}")
    print(f"  concepts found {', '.join(report.concepts_found)}; samples per concept {report.concept_counts}")
    print(f"  all four in {report.consistency.complete} of {report.consistency.repeats} mixture fits")
    print(f"  {report.concept_seconds:.1f} s concepts, {report.dynamics_seconds:.1f} s BNN (ADVI)")
    return 0


def resolve_model(store: Any, spec: str) -> Path:
    """A model folder from ``--model``: a training run id, or a folder path ('shipped': data/)."""
    from jenga_core.experiments.play import model_folder
    from jenga_core.store.store import StoreError

    try:
        return model_folder(store, spec, get_settings().shipped_model)[0]
    except StoreError as exc:
        raise SystemExit(f"jenga: {exc}") from exc


def cmd_play(args: argparse.Namespace) -> int:
    _prepare_gl()
    from jenga_core.control.hma import HMAConfig
    from jenga_core.experiments.play import PLAY_SEED, Games, PlayRequest, player_for
    from jenga_core.store.schema import SessionKind
    from jenga_core.store.store import StoreError
    from server.robot_play import robot_play_fields

    if args.seed is None:
        args.seed = PLAY_SEED
    store = open_store()
    player = player_for(args.model)
    if player != "hma" and (args.robot or args.noise):
        raise SystemExit(f"jenga: the {player} player plays simulated towers on their true state (no --robot, --noise)")
    folder = resolve_model(store, args.model) if player == "hma" else None
    defaults = HMAConfig()
    hma = replace(
        defaults,
        retract_threshold=args.retract_threshold or defaults.retract_threshold,
        retract_consecutive=args.retract_steps or defaults.retract_consecutive,
    )
    try:
        request = PlayRequest(
            model_dir=folder,
            towers=args.towers,
            seed=args.seed,
            max_pushes=args.max_pushes,
            noise=args.noise,
            inference=args.inference,
            expected_max=args.expected_max,
            workers=args.workers,
            model_run=int(args.model) if args.model.isdigit() else None,
            controller=hma,
            player=player,
            oracle_ceiling=args.oracle,
            **(robot_play_fields(get_settings(), args.robot) if args.robot else {}),
        )
        games = Games(store, request)
        kind = SessionKind.ROBOT if args.robot else SessionKind.SIM
        run_id = games.open(code_version=code_version(), session=kind)  # a bad model records nothing
    except (ValueError, StoreError) as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    who = {"oracle": "the oracle (perfect knowledge of the simulated tower)", "exploration": "the exploration policy"}
    print(
        f"run {run_id}: playing {args.towers} tower(s) from seed {args.seed} with {who.get(player, folder)}",
        file=sys.stderr,
    )
    monitor = BarMonitor("playing")
    try:
        results = games.run(monitor)
    finally:
        monitor.close()
    return _report_games(run_id, folder or player, request.params()["tower_seeds"], results, args.json)


def cmd_calibrate(args: argparse.Namespace) -> int:
    _prepare_gl()
    from jenga_core.experiments.play import segmenter_factory
    from jenga_core.perception.calibration import CALIBRATION_TOWERS, CalibrationConfig
    from jenga_core.robot.calibrate import measure_driver
    from jenga_core.robot.interface import RobotError
    from jenga_core.robot.registry import load_driver
    from server.robot_play import calibration_file, robot_game_config, robot_segmenter

    settings = get_settings()
    towers = tuple(args.towers) if args.towers else CALIBRATION_TOWERS
    how = robot_segmenter(settings)  # not the driver's present calibration: it may be what is being redone
    segmenter = segmenter_factory(how["segmenter"], how.get("segmenter_weights"))()
    out = args.out or calibration_file(settings, args.robot)
    per_tower = CalibrationConfig().movable + CalibrationConfig().stuck
    bar = _progress(per_tower * len(towers), "calibrating", "push")
    try:
        robot = load_driver(args.robot)()
        robot.connect()
        try:
            calibration = measure_driver(
                robot,
                segmenter,
                towers=towers,
                steps=args.steps,
                options=robot_game_config(),
                driver=args.robot,
                segmenter_name=how["segmenter"],
                progress=lambda _block: bar.update(1),
            )
        finally:
            robot.disconnect()
    except (RobotError, ValueError) as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    finally:
        bar.close()
    calibration.save(out)
    if args.json:
        _emit_json({**calibration.to_json(), "file": str(out)})
        return 0
    print(f"driver {args.robot}, segmenter {how['segmenter']}: estimate - truth")
    print(calibration.table())
    print(f"written to {out}; robot sessions through {args.robot} now assume this observation noise")
    return 0


def _report_games(run_id: int, folder: Path | str, seeds: list[int], results: list[Any], as_json: bool) -> int:
    from jenga_core.experiments.play import games_summary
    from jenga_core.game.play import table1_counts

    games = [g for g, _ in results]
    doc: dict[str, Any] = {"run_id": run_id, "model": str(folder), **games_summary(results)}
    doc["tower_seeds"] = seeds
    mean, (lo, hi), exp_mean = doc["score_mean"], doc["score_ci95"], doc["expected_max_mean"]
    table = table1_counts(games)
    if as_json:
        _emit_json(doc)
        return 0
    print(f"run {run_id}: {len(games)} game(s) with {folder}")
    for g, e in results:
        ceiling = "unknown" if e is None else e
        oracle = "" if g.oracle_max is None else f", oracle {g.oracle_max}"
        print(
            f"  tower {g.tower_seed}: {g.score} consecutive extractions (max {ceiling}{oracle}), {g.termination.value}"
        )
    ceiling_mean = "unknown" if exp_mean is None else f"{exp_mean:.1f}"
    print(f"  mean {mean:.2f}, 95% interval [{lo:.2f}, {hi:.2f}]; expected maximum {ceiling_mean}")
    if doc["fraction_of_max"] is not None:
        print(f"  {100 * doc['fraction_of_max']:.1f}% of the expected maximum", end="")
        if doc["fraction_of_oracle"] is not None:
            print(
                f", {100 * doc['fraction_of_oracle']:.1f}% of the oracle's score ({doc['oracle_max_mean']:.1f})", end=""
            )
        print()
    print(f"  {doc['clean_endings']} of {len(games)} games ended without a drop or a topple")
    print(_table1_text(table))
    return 0


def _table1_text(table: Any) -> str:
    lines = ["  blocks  action   tries  successes"]
    for label, counts in (("all", table.all), ("side", table.side), ("middle", table.middle)):
        for action in ("push", "extract", "place"):
            tries = getattr(counts, f"{action}_tries")
            ok = getattr(counts, f"{action}_successes")
            rate = f"{100 * ok / tries:.1f}%" if tries else "-"
            lines.append(f"  {label:<7} {action:<8} {tries:>5}  {ok:>5} ({rate})")
    return "\n".join(lines)


def _model_for_bench(spec: str) -> Any:
    from jenga_core.models.hma import HMAModel

    store = open_store()
    return HMAModel.load(resolve_model(store, spec))


def _bench_pushes(args: argparse.Namespace) -> list[Any]:
    """Recorded pushes for the inference bench: from the trial database's explorations (finished,
    or stopped part-way: their pushes are whole), else, or when they hold too few long pushes,
    from towers explored here (seeds 0, 1, ...) until there are enough."""
    import numpy as np

    from jenga_core.bench.inference import pick_pushes
    from jenga_core.game.exploration import ExplorationConfig, explore_tower
    from jenga_core.models.transitions import TransitionSet
    from jenga_core.store.schema import RunKind, RunStatus

    store = open_store()
    ended = (RunStatus.FINISHED, RunStatus.INTERRUPTED, RunStatus.CANCELLED)
    runs = args.runs or [
        r.id for status in ended for r in store.list_runs(kind=RunKind.EXPLORATION, status=status, limit=50)
    ]
    rng = np.random.default_rng(args.seed)
    if runs:
        try:
            recorded = TransitionSet.from_store(store, sorted(runs))
            return pick_pushes(recorded, args.pushes, rng, min_steps=args.max_steps)
        except ValueError as exc:
            if args.runs:
                raise SystemExit(f"jenga: runs {args.runs}: {exc}") from exc
    pushes: list[Any] = []
    for seed in range(BENCH_TOWERS):
        print(f"the trial database has too few long pushes: exploring tower {seed} here", file=sys.stderr)
        pushes += explore_tower(seed, ExplorationConfig()).pushes
        try:
            return pick_pushes(TransitionSet.from_pushes(pushes), args.pushes, rng, min_steps=args.max_steps)
        except ValueError:
            continue
    raise SystemExit(f"jenga: {BENCH_TOWERS} towers gave fewer than {args.pushes} pushes of {args.max_steps} samples")


BENCH_TOWERS = 5
"""Towers ``jenga bench inference`` explores at most when the trial database has too few pushes."""


def cmd_bench_inference(args: argparse.Namespace) -> int:
    from jenga_core.bench.inference import bench_inference
    from jenga_core.inference.mcmc import MCMCConfig

    model = _model_for_bench(args.model)
    pushes = _bench_pushes(args)
    cores = min(args.chains, os.cpu_count() or 1)
    mcmc = MCMCConfig(chains=args.chains, draws=args.draws, tune=args.tune, cores=cores, seed=args.seed)
    result = bench_inference(model.dynamics, pushes, mcmc=mcmc, max_steps=args.max_steps, seed=args.seed)
    if args.json:
        _emit_json(asdict(result))
        return 0
    print(
        f"jenga bench inference: {result.updates} updates over {result.pushes} recorded pushes (noisy),"
        f" window {result.window}"
    )
    print(f"  exact   {result.exact_ms_median:9.3f} ms median, {result.exact_ms_p95:.3f} ms p95  (target < 2 ms)")
    print(
        f"  mcmc    {result.mcmc_ms_median:9.1f} ms median, {result.mcmc_ms_p95:.1f} ms p95"
        f"  ({result.chains} chains x {result.draws} draws, {result.tune} tune, {result.cores} cores;"
        f" first call {result.mcmc_first_s:.1f} s; paper 500 ms)"
    )
    print(f"  TV distance {result.tv_mean:.4f} mean, {result.tv_max:.4f} max (target mean < 0.05)")
    print(f"  same most likely concept in {result.argmax_agreement:.0%} of updates")
    return 0


def cmd_bench_control(args: argparse.Namespace) -> int:
    from threadpoolctl import threadpool_limits

    from jenga_core.bench.control import bench_control
    from jenga_core.inference.exact import ExactInference

    model = _model_for_bench(args.model)
    with threadpool_limits(limits=1):
        result = bench_control(
            model.dynamics, ExactInference(model.dynamics), pushes=args.pushes, steps=args.steps, seed=args.seed
        )
    if args.json:
        _emit_json(asdict(result))
        return 0
    print(f"jenga bench control: {result.decisions} decisions (exact inference + MPC), one thread")
    print(f"  {result.decisions_per_second:8.1f} decisions/s  (target >= 500; the paper's loop ran at 0.5 Hz)")
    print(f"  inference {result.inference_ms:6.2f} ms, MPC {result.mpc_ms:6.2f} ms a decision")
    print(
        f"  MPC: {result.samples} sequences x {result.horizon} steps,"
        f" {result.concepts_rolled_out:.2f} concepts rolled out on average"
    )
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    """The paper's Fig. 3 (concepts), Fig. 4 (friction cone; resistance against height) and
    Fig. 5 (belief over a stuck and an easy push) for a trained model, as PNGs."""
    _prepare_gl()
    from jenga_core.experiments.figures import analysis_figures
    from jenga_core.models.hma import HMAModel

    store = open_store()
    folder = resolve_model(store, args.model)
    model = HMAModel.load(folder)
    data, runs = _transitions(store, args.runs, None)
    out = args.out or get_settings().data_dir / "figures" / folder.name
    figures = analysis_figures(model, data, out, args.seed)
    cone, resistance = figures.friction_cone, figures.resistance_height
    doc = {
        "model": str(folder),
        "exploration_runs": runs,
        "folder": str(out),
        "files": {name: str(path) for name, path in figures.files.items()},
        "skipped": figures.skipped,
        "friction_cone": asdict(cone) if cone is not None else None,
        "resistance_height": asdict(resistance) if resistance is not None else None,
        "final_beliefs": figures.final_beliefs,
    }
    if args.json:
        _emit_json(doc)
        return 0
    print(f"figures of {folder} in {out}")
    if cone is not None:
        print(
            f"  Fig. 4A: {cone.inside:.1%} of predicted forces inside the friction cone (mu {cone.mu}, "
            f"tolerance {cone.tolerance} N); measured {cone.measured_inside:.1%}"
        )
    if resistance is not None:
        print(
            f"  Fig. 4B: resistance against height: predicted slope {resistance.slope:.2f} N/m "
            f"(rank correlation {resistance.rank_correlation:+.2f}); measured {resistance.measured_slope:.2f} N/m "
            f"({resistance.measured_rank_correlation:+.2f})"
        )
    for name, p in figures.final_beliefs.items():
        print(f"  Fig. 5: {name}: final belief " + ", ".join(f"{label} {v:.2f}" for label, v in p.items()))
    for name, why in figures.skipped.items():
        print(f"  {name} left out: {why}")
    return 0


def cmd_table1(args: argparse.Namespace) -> int:
    from jenga_core.game.play import table1_counts

    store = open_store()
    towers = store.tower_outcomes(args.runs)
    table = table1_counts(towers)
    if args.json:
        _emit_json({"runs": args.runs, "towers": len(towers), **asdict(table)})
        return 0
    print(f"Table 1 over {len(towers)} tower(s) of run(s) {args.runs}")
    print(_table1_text(table))
    return 0


def add_bench_commands(bench: Any) -> None:
    p = bench.add_parser("evaluate", help="learning-curve cells per hour on 1 and 2 workers; the full grid's hours")
    p.add_argument("--budget", type=_positive_int, default=100)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_evaluate)
    p = bench.add_parser("inference", help="exact vs MCMC inference: latency per update and TV distance")
    p.add_argument("--model", default="shipped", help="training run id, a model folder, or 'shipped'")
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration runs to take pushes from")
    p.add_argument("--pushes", type=_positive_int, default=3)
    p.add_argument("--max-steps", type=_positive_int, default=8, help="updates per push (its first N prefixes)")
    p.add_argument("--chains", type=_positive_int, default=4)
    p.add_argument("--draws", type=_positive_int, default=3000)
    p.add_argument("--tune", type=_positive_int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_inference)
    p = bench.add_parser("control", help="HMA control decisions per second (inference + MPC), one thread")
    p.add_argument("--model", default="shipped", help="training run id, a model folder, or 'shipped'")
    p.add_argument("--pushes", type=_positive_int, default=4)
    p.add_argument("--steps", type=_positive_int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_control)


def cmd_evaluate(args: argparse.Namespace) -> int:
    _prepare_gl()
    from jenga_core.experiments.cells import parse_cell
    from jenga_core.experiments.evaluate import PRESETS, EvaluateRequest, Evaluation

    if args.nice:
        os.nice(args.nice)
    if args.assemble is not None:
        return _assemble(args)
    if args.resume is not None:
        if args.methods or args.attempts is not None or args.seed is not None or args.preset is not None:
            raise SystemExit(
                "jenga: --resume goes on with the run's own config: leave out --preset/--methods/--attempts/--seed"
            )
        return _resume_evaluation(args)
    args.preset = args.preset or "full"
    config = PRESETS[args.preset]
    only = None
    if args.cell is not None:
        try:
            only = parse_cell(args.cell)
        except ValueError as exc:
            raise SystemExit(f"jenga: --cell: {exc}") from exc
    changes: dict[str, Any] = {}
    if args.methods:
        changes["methods"] = tuple(args.methods)
    if args.attempts is not None:
        changes["attempts"] = args.attempts
    if args.seed is not None:
        changes["seed"] = args.seed
    try:
        config = replace(config, **changes)
        cells = None if args.cells is None else str(args.cells.resolve())
        ray = args.ray_address or get_settings().ray_address
        request = EvaluateRequest(config, args.preset, args.workers, ray, cells=cells, only=only)
    except ValueError as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    settings = get_settings()
    store = open_store()
    evaluation = Evaluation(store, settings.database, request, settings.data_dir / "evaluations")
    run_id = evaluation.open(code_version=code_version())
    what = f"cell {args.cell}" if only else f"learning curve, methods {config.methods}"
    where = f", cells in {cells}" if cells else ""
    print(f"run {run_id}: {what}, preset {args.preset}{where}", file=sys.stderr)
    return _run_evaluation(args, evaluation, run_id)


def _assemble(args: argparse.Namespace) -> int:
    from jenga_core.experiments.assemble import assemble
    from jenga_core.experiments.cells import CellFolderError

    try:
        result = assemble(args.assemble, partial=args.partial)
    except CellFolderError as exc:
        raise SystemExit(f"jenga: --assemble: {exc}") from exc
    curve = result.curve
    doc = {
        "folder": str(args.assemble),
        "preset": result.preset,
        "fingerprint": result.fingerprint,
        "cells": result.cells,
        "missing": len(result.missing),
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "files": {k: str(v) for k, v in result.files.items()},
    }
    if args.json:
        _emit_json(doc)
        return 0
    state = "complete" if not result.missing else f"partial, {len(result.missing)} cells missing"
    print(f"{args.assemble}: {result.cells} cells ({state}); {result.fingerprint}")
    print(f"  ceilings: expected maximum {curve.expected_max:.2f}, oracle {curve.oracle_max:.2f}")
    for p in curve.points:
        interval = f"[{p.ci_low:5.2f}, {p.ci_high:5.2f}]"
        print(f"  {p.method:12s} {p.budget:7d} samples  {p.mean:5.2f}  {interval}  n={p.attempts}")
    for name, path in result.files.items():
        print(f"  {name}: {path}")
    return 0


def _resume_evaluation(args: argparse.Namespace) -> int:
    from jenga_core.experiments.evaluate import Evaluation
    from jenga_core.store.store import StoreError

    settings = get_settings()
    store = open_store()
    try:
        evaluation = Evaluation.resuming(
            store,
            settings.database,
            args.resume,
            settings.data_dir / "evaluations",
            workers=args.workers,
            ray_address=args.ray_address or settings.ray_address,
        )
    except (StoreError, ValueError, TypeError) as exc:
        raise SystemExit(f"jenga: cannot resume run {args.resume}: {exc}") from exc
    print(f"run {args.resume}: learning curve resumed, methods {evaluation.request.config.methods}", file=sys.stderr)
    return _run_evaluation(args, evaluation, args.resume)


def _run_evaluation(args: argparse.Namespace, evaluation: Evaluation, run_id: int) -> int:
    from jenga_core.experiments.evaluate import METHODS

    settings = get_settings()
    monitor = BarMonitor("evaluating")
    try:
        curve, results = evaluation.run(monitor)
    finally:
        monitor.close()
    if evaluation.checked is not None:
        return _report_cell(args, evaluation)
    figures = evaluation.figures
    shown = {name: str(path) for name, path in figures.files.items()} if figures else {}
    left_out = figures.skipped if figures else {}
    doc = {
        "run_id": run_id,
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90": curve.samples_to_90,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "cells": len(results),
        "csv": str(settings.data_dir / "evaluations" / f"run-{run_id}" / "curve.csv"),
        "png": str(settings.data_dir / "evaluations" / f"run-{run_id}" / "curve.png"),
        "figures": shown,
        "figures_left_out": left_out,
    }
    if args.json:
        _emit_json(doc)
        return 0
    print(f"run {run_id}: {len(results)} cells; expected maximum {curve.expected_max:.1f}")
    for method in METHODS:
        for p in curve.of(method):
            print(f"  {method:12s} {p.budget:7d} samples  {p.mean:5.2f}  [{p.ci_low:5.2f}, {p.ci_high:5.2f}]")
    print(f"  samples to 90% of the maximum: {curve.samples_to_90}")
    print(f"  {doc['csv']}\n  {doc['png']}")
    for name, path in shown.items():
        print(f"  {name}: {path}")
    for name, why in left_out.items():
        print(f"  {name} left out: {why}")
    return 0


def _report_cell(args: argparse.Namespace, evaluation: Evaluation) -> int:
    """The one cell of ``--cell``: its document, and whether it matches the folder's."""
    assert evaluation.checked is not None
    stored, fresh = evaluation.checked
    if fresh is None:
        raise SystemExit("jenga: the cell did not run")
    doc = fresh.to_json()
    if stored is not None:
        doc["matches_committed"] = stored.scores == fresh.scores
        doc["committed_scores"] = list(stored.scores)
    if args.json:
        _emit_json(doc)
    else:
        print(f"cell {fresh.name}: scores {list(fresh.scores)} (mean {fresh.score:.2f}), {fresh.seconds:.0f} s")
        print(f"  expected maximum {list(fresh.expected_max)}, placed {list(fresh.placed)}")
        print(f"  terminations {list(fresh.terminations)}; {fresh.fingerprint}")
        if stored is not None:
            same = "the same" if stored.scores == fresh.scores else "NOT the same"
            print(f"  the folder's document: scores {list(stored.scores)}: {same}")
    return 0 if stored is None or stored.scores == fresh.scores else 1


def cmd_bench_evaluate(args: argparse.Namespace) -> int:
    _prepare_gl()

    from jenga_core.bench.evaluate import bench_evaluate

    with scratch_dir("jenga-bench-evaluate-") as tmp:
        result = bench_evaluate(Path(tmp), budget=args.budget)
    if args.json:
        _emit_json(asdict(result))
        return 0
    print(f"jenga bench evaluate: one cell per method, {result.budget} samples, whole games on 1 test tower")
    for rate in result.rates:
        print(
            f"  {rate.workers} worker(s): {rate.cells} cells in {rate.wall_s:.0f} s = {rate.cells_per_hour:.0f} cells/h"
        )
    for method, fit in result.fit_seconds.items():
        print(f"  {method:12s} fit {fit:6.1f} s, play {result.play_seconds[method]:6.1f} s a tower")
    print(f"  full curve ({result.full_cells} cells, 2 workers): about {result.full_curve_hours:.1f} h")
    return 0


def cmd_science(args: argparse.Namespace) -> int:
    """The science version and its digest (what ``tests/jenga_core/test_science.py`` holds it to)."""
    _prepare_gl()
    import mujoco
    from threadpoolctl import threadpool_limits

    from jenga_core.science import science_digest

    with threadpool_limits(limits=1):
        digest = science_digest()
    if args.json:
        _emit_json(digest.to_json())
        return 0
    print(f"science version {digest.science_version} (MuJoCo {mujoco.__version__})")
    for part, values in digest.parts.items():
        shown = ", ".join(f"{k} {v}" for k, v in values.items() if not isinstance(v, list))
        print(f"  {part}: {shown}")
    print("  (--json for the whole digest)")
    return 0


def _add_science(sub: Any) -> None:
    p = sub.add_parser("science", help="the science version and the digest of a short fixed exploration, fit and game")
    p.add_argument("--json", action="store_true", help="print the whole digest as one JSON object")
    p.set_defaults(func=cmd_science)


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="the learning curve (Fig. 2B): every method against sample budgets")
    p.add_argument("--preset", choices=["ci", "full"], default=None, help="default full")
    p.add_argument(
        "--resume", type=int, default=None, metavar="RUN", help="go on with an interrupted, failed or cancelled run"
    )
    p.add_argument("--methods", nargs="*", default=None, help="some of hma mixture feedforward ppo")
    p.add_argument("--attempts", type=_positive_int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--workers", type=_positive_int, default=2, help="worker processes (one core each)")
    p.add_argument("--ray-address", default=None, help="run the cells on this Ray cluster (e.g. auto)")
    p.add_argument(
        "--cells",
        type=Path,
        default=None,
        metavar="DIR",
        help="a cell folder (e.g. data/evaluations/full): run only the cells it lacks, writing each as it ends",
    )
    p.add_argument(
        "--cell", default=None, metavar="METHOD:BUDGET:ATTEMPT", help="run this one cell alone (e.g. hma:100:3)"
    )
    p.add_argument("--assemble", type=Path, default=None, metavar="DIR", help="write a cell folder's curve and README")
    p.add_argument("--partial", action="store_true", help="with --assemble: draw the curve of the cells there so far")
    p.add_argument("--nice", type=int, default=0, help="lower this process's priority by N (os.nice), workers too")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)


def add_commands(sub: Any) -> None:
    _add_science(sub)
    _add_evaluate(sub)

    p = sub.add_parser("concepts", help="learn concepts from exploration: consistency and Fig. 3")
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration run ids (default: all finished)")
    p.add_argument("--samples", type=_positive_int, default=None, help="use only the first N samples")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=_positive_int, default=10)
    p.add_argument("--plot", type=Path, default=None, help="PNG path (default data/figures/concepts.png)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_concepts)

    p = sub.add_parser("figures", help="the paper's Fig. 3, 4 and 5 for a trained model, as PNGs")
    p.add_argument("--model", default="shipped", help="training run id, a model folder, or 'shipped'")
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration runs (default: all finished)")
    p.add_argument("--seed", type=int, default=1000, help="tower whose stuck and easy pushes Fig. 5 shows")
    p.add_argument("--out", type=Path, default=None, help="folder (default data/figures/<model>)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("table1", help="the paper's Table 1 (push, extract, place tries and successes) of runs")
    p.add_argument("--runs", type=int, nargs="+", required=True, help="exploration or game run ids")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_table1)

    p = sub.add_parser("train", help="exploration data -> concepts -> BNN; recorded as a training run")
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration run ids (default: all finished)")
    p.add_argument("--samples", type=_positive_int, default=None, help="train on the first N samples only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=_positive_int, default=None, help="ADVI iterations (default: BNNConfig's)")
    p.add_argument("--out", type=Path, default=None, help="also write the model folder here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    _add_play(sub)

    p = sub.add_parser(
        "calibrate", help="measure a robot driver's estimate errors on calibration towers: its games' observation noise"
    )
    p.add_argument("--robot", default="emulated", metavar="DRIVER", help="the driver (default emulated)")
    p.add_argument("--towers", type=int, nargs="*", default=None, help="calibration tower seeds (default 999 998 997)")
    p.add_argument("--steps", type=_positive_int, default=30, help="samples a push at most")
    p.add_argument("--out", type=Path, default=None, help="file (default JENGA_ROBOT_CALIBRATION_DIR/<driver>.json)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate)


def _add_play(sub: Any) -> None:
    p = sub.add_parser("play", help="play games on unseen towers with a trained HMA model; recorded")
    p.add_argument(
        "--model",
        required=True,
        help="training run id, a model folder, 'shipped'; or no model: 'oracle' (perfect knowledge of the simulated "
        "tower) or 'exploration' (the paper's base exploration policy)",
    )
    p.add_argument("--towers", type=_positive_int, default=1)
    p.add_argument("--seed", type=int, default=None, help="seed of the test towers (default 1000)")
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--max-pushes", type=_positive_int, default=None)
    p.add_argument("--noise", action="store_true", help="the controller observes with sensor noise")
    p.add_argument(
        "--robot",
        nargs="?",
        const="emulated",
        default=None,
        metavar="DRIVER",
        help="play through this robot driver (default emulated) as a robot session does; recorded as robot runs",
    )
    p.add_argument(
        "--inference",
        choices=["window", "hmm"],
        default="window",
        help="concept inference: the exact engine over a window (default) or the HMM filter over the push",
    )
    p.add_argument("--retract-threshold", type=float, default=None, help="retract when P(no move) exceeds this")
    p.add_argument("--retract-steps", type=_positive_int, default=None, help="...for this many steps in a row")
    p.add_argument(
        "--no-expected-max", dest="expected_max", action="store_false", help="skip probing each tower's movable blocks"
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="also let the oracle play each tower: its score is the ceiling beside the static expected maximum",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_play)
