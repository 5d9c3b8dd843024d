"""``jenga bench ...``: the benchmarks, each printing its figures beside their targets."""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from server.cli._common import (
    command,
    group,
    in_scratch,
    json_flag,
    open_store,
    positive_int,
    prepare_gl,
    progress,
    report,
    resolve_model,
)
from server.settings import get_settings

if TYPE_CHECKING:
    from jenga_core.bench.control import ControlBench
    from jenga_core.bench.evaluate import EvaluateBench
    from jenga_core.bench.inference import InferenceBench
    from jenga_core.bench.perception import PerceptionBench
    from jenga_core.bench.sim import SimBench
    from jenga_core.bench.store import StoreBench
    from jenga_core.models.hma import HMAModel
    from server.ops.bench import ServerBench, StreamBench

BENCH_TOWERS = 5
"""Towers ``jenga bench inference`` explores at most when the trial database has too few pushes."""

MODEL_HELP = "training run id, a model folder, or 'shipped'"


def add_commands(sub: Any) -> None:
    bench = group(sub, "bench", "benchmarks")
    p = command(bench, "sim", "push samples per second of the exploration loop, one core", cmd_bench_sim)
    p.add_argument("--towers", type=positive_int, default=2, help="towers explored")
    p.add_argument("--seed", type=int, default=0, help="the towers' seeds are drawn from it")
    json_flag(p)
    p = command(
        bench, "perception", "pose error of pushed blocks from the rig camera, IoU, ms a frame", cmd_bench_perception
    )
    p.add_argument("--seed", type=int, default=0, help="the tower")
    p.add_argument("--pushes", type=positive_int, default=3, help="blocks pushed")
    p.add_argument("--steps", type=positive_int, default=30, help="samples a push at most")
    p.add_argument(
        "--offsets",
        type=_mm_list,
        default="0",
        help="contact locations to push each block at, mm across the face from its centre"
        " (comma list; clipped to what the fingertip can reach)",
    )
    json_flag(p)
    p = command(bench, "store", "trial database insert, read-back and query speed", cmd_bench_store)
    p.add_argument("--samples", type=positive_int, default=100_000, help="samples inserted and read back")
    p.add_argument("--runs", type=positive_int, default=10_000, help="runs the run list is queried over")
    json_flag(p)
    p = command(
        bench,
        "server",
        "pose latency to viser, REST latency over 10,000 runs, sessions side by side",
        cmd_bench_server,
    )
    p.add_argument("--runs", type=positive_int, default=10_000, help="runs in the database the REST reads page over")
    p.add_argument("--window", type=float, default=20.0, help="seconds each session count is measured")
    json_flag(p)
    p = command(bench, "streams", "a session's rate while a hundred clients follow its event stream", cmd_bench_streams)
    p.add_argument("--clients", type=positive_int, default=100, help="clients following the stream")
    p.add_argument("--window", type=float, default=20.0, help="seconds of each measurement window")
    json_flag(p)
    p = command(
        bench,
        "evaluate",
        "learning-curve cells per hour on 1 and 2 workers; the full grid's hours",
        cmd_bench_evaluate,
    )
    p.add_argument("--budget", type=positive_int, default=100, help="training samples of each cell")
    json_flag(p)
    p = command(bench, "inference", "exact vs MCMC inference: latency per update and TV distance", cmd_bench_inference)
    p.add_argument("--model", default="shipped", help=MODEL_HELP)
    p.add_argument(
        "--runs",
        type=int,
        nargs="*",
        default=None,
        help="exploration runs to take pushes from (default: the ended ones, else towers explored here)",
    )
    p.add_argument("--pushes", type=positive_int, default=3, help="recorded pushes")
    p.add_argument("--max-steps", type=positive_int, default=8, help="updates per push (its first N prefixes)")
    p.add_argument("--chains", type=positive_int, default=4, help="MCMC chains")
    p.add_argument("--draws", type=positive_int, default=3000, help="MCMC draws a chain")
    p.add_argument("--tune", type=positive_int, default=500, help="MCMC tuning steps a chain")
    p.add_argument("--seed", type=int, default=0, help="seed of the push choice and the chains")
    json_flag(p)
    p = command(bench, "control", "HMA control decisions per second (inference + MPC), one thread", cmd_bench_control)
    p.add_argument("--model", default="shipped", help=MODEL_HELP)
    p.add_argument("--pushes", type=positive_int, default=4, help="pushes controlled")
    p.add_argument("--steps", type=positive_int, default=30, help="decisions a push")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic pushes' dynamics")
    json_flag(p)


def _mm_list(text: str) -> tuple[float, ...]:
    """A comma list of finite millimetre values, e.g. ``0,5,-5``."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be numbers (mm) separated by commas, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"must be finite numbers (mm), got {text!r}")
    return values


# -- the simulation, perception and the store -----------------------------------------------
def cmd_bench_sim(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.bench.sim import bench_sim

    bar = progress(args.towers, "bench sim", "tower")
    result = bench_sim(args.towers, args.seed, on_tower=lambda: bar.update(1))
    bar.close()
    return report(args, asdict(result), lambda: _sim_text(args, result))


def _sim_text(args: argparse.Namespace, result: SimBench) -> str:
    rest = result.rest
    return "\n".join(
        [
            f"jenga bench sim: {args.towers} tower(s), seed {args.seed}, one core",
            f"  exploration loop     {result.samples_per_second:8.1f} samples/s  (target >= 30; paper 3.3)",
            f"  pushing only         {result.push_samples_per_second:8.1f} samples/s",
            f"  real-time factor     {result.real_time_factor:8.2f} x  (simulated s per wall s)",
            f"  physics steps        {result.steps_per_second:8.0f} steps/s at dt {result.timestep * 1e3:g} ms",
            f"  time split           push {result.push_share:.0%}, extract/place {result.extract_share:.0%},"
            f" other {result.other_share:.0%}",
            f"  samples {result.samples}, pushes {result.pushes}, wall {result.wall_time:.1f} s",
            f"  tower at rest        {rest.asleep_rest_steps_per_second:8.0f} steps/s asleep,"
            f" {rest.awake_rest_steps_per_second:.0f} awake ({rest.speedup:.0f} x; sleeping islands)",
            f"  settling in a game   {rest.asleep_settle_wall:8.2f} s asleep, {rest.awake_settle_wall:.2f} s awake"
            f" ({rest.settle_speedup:.1f} x; {rest.settles} settles of a {rest.game_pushes}-push game,"
            f" {rest.asleep_settle_waited:.1f} and {rest.awake_settle_waited:.1f} s simulated)",
        ]
    )


def cmd_bench_perception(args: argparse.Namespace) -> int:
    prepare_gl()
    import torch

    from jenga_core.bench.perception import bench_perception
    from jenga_core.perception.segnet import SegNetSegmenter, load_segnet

    torch.set_num_threads(1)  # one core, as the other figures
    weights = get_settings().perception_weights
    segmenters = {}
    if weights.is_file():
        segmenters["segnet"] = SegNetSegmenter(load_segnet(weights)[0])
    else:
        print(f"jenga bench perception: no learned segmenter at {weights} (JENGA_PERCEPTION_WEIGHTS)", file=sys.stderr)
    offsets = tuple(w / 1000 for w in args.offsets)
    result = bench_perception(args.seed, pushes=args.pushes, steps=args.steps, segmenters=segmenters, offsets=offsets)
    return report(args, asdict(result), lambda: _perception_text(result))


def _perception_text(result: PerceptionBench) -> str:
    from jenga_core.bench.perception import LOST_MM

    lines = [
        f"jenga bench perception: {result.pushes} pushes ({', '.join(result.blocks)}) of tower {result.seed},"
        f" {result.frames} frames from the rig camera",
        "  pushed block's pose error, median along the push (start / middle / end / all); target < 2 mm, < 3 deg;",
        "  segmenters: MuJoCo's exact masks (the tracker alone), the OpenCV baseline, the learned net; one thread",
    ]
    for name, f in result.figures.items():
        lines += [
            f"  {name:14s} {f.start_mm:5.2f} / {f.middle_mm:5.2f} / {f.end_mm:5.2f} / {f.all_mm:5.2f} mm"
            f"   {f.all_deg:5.2f} deg   (best frame alone {f.argmax_all_mm:5.2f} mm)",
            f"  {'':14s} instance IoU {f.push_iou:.2f} on the push frames, {f.synthetic_iou:.2f} on synthetic;"
            f" {f.ms_per_frame:.0f} ms a frame (target < 100)",
            f"  {'':14s} lost (end > {LOST_MM:g} mm) {f.lost_pushes}/{result.pushes} pushes, worst end"
            f" {f.worst_end_mm:.1f} mm, {f.recoveries} recovered frames; camera alone: {f.camera_only_all_mm:.2f} mm,"
            f" lost {f.camera_only_lost_pushes}/{result.pushes}, worst end {f.camera_only_worst_end_mm:.1f} mm",
        ]
    return "\n".join(lines)


def cmd_bench_store(args: argparse.Namespace) -> int:
    from jenga_core.bench.store import bench_store

    result = bench_store(samples=args.samples, runs=args.runs, folder=get_settings().data_dir)
    return report(args, asdict(result), lambda: _store_text(result))


def _store_text(result: StoreBench) -> str:
    return "\n".join(
        [
            f"jenga bench store: {result.database}",
            f"  insert   {result.insert_samples_per_second:10.0f} samples/s  ({result.samples} samples,"
            " one transaction a push; target >= 50,000)",
            f"  read     {result.read_seconds:10.3f} s for {result.read_samples} samples as arrays (target < 0.5 s)",
            f"  list     {result.list_ms_median:10.2f} ms median, {result.list_ms_p95:.2f} ms p95,"
            f" filtered and paged over {result.runs} runs (target < 20 ms)",
        ]
    )


# -- the served lab (server.ops.bench) ------------------------------------------------------
def cmd_bench_server(args: argparse.Namespace) -> int:
    prepare_gl()
    from server.ops.bench import bench_server

    result = in_scratch("jenga-bench-server-", lambda tmp: bench_server(tmp, runs=args.runs, window_s=args.window))
    return report(args, asdict(result), lambda: _server_text(result))


def _server_text(result: ServerBench) -> str:
    lines = [
        "jenga bench server (127.0.0.1, this machine)",
        f"  pose to viser client  p50 {result.pose_latency_p50_ms:6.1f} ms  p95 {result.pose_latency_p95_ms:6.1f} ms"
        f"  max {result.pose_latency_max_ms:6.1f} ms ({result.pose_received}/{result.pose_frames} frames;"
        " target p95 < 100 ms)",
        f"  GET /api/v1/runs      p50 {result.rest_p50_ms:6.1f} ms  p95 {result.rest_p95_ms:6.1f} ms"
        f" over {result.runs_in_database} runs, {result.rest_requests} requests (target p95 < 20 ms)",
        f"    sorted by a summary, filtered on config.max_pushes: p50 {result.rest_sorted_p50_ms:6.1f} ms"
        f"  p95 {result.rest_sorted_p95_ms:6.1f} ms (target p95 <= 20 ms)",
    ]
    for rate in result.session_rates:
        each = ", ".join(f"{r:.1f}" for r in rate.samples_per_second)
        lines.append(f"  {rate.sessions} session(s) side by side: {each} samples/s each over {rate.window_s:.0f} s")
    lines.append(
        f"  sessions at full rate: {result.full_rate_sessions}"
        f" (each keeping {100 * result.full_rate_fraction:.0f}% of one session's rate)"
    )
    return "\n".join(lines)


def cmd_bench_streams(args: argparse.Namespace) -> int:
    prepare_gl()
    from server.ops.bench import bench_streams

    result = in_scratch(
        "jenga-bench-streams-", lambda tmp: bench_streams(tmp, clients=args.clients, window_s=args.window)
    )
    doc = {**asdict(result), "kept_rate": result.kept_rate, "lossless": result.lossless}
    return report(args, doc, lambda: _streams_text(result), 0 if result.lossless else 1)


def _streams_text(result: StreamBench) -> str:
    control = ", ".join(f"{r:.1f}" for r in result.control)
    lab = ", ".join(f"{c:.2f}" for c in result.server_cores)
    return "\n".join(
        [
            f"jenga bench streams: one session exploring, {result.clients} clients (127.0.0.1, this machine)",
            f"  samples/s  alone {result.before:.1f}, with {result.clients} streams {result.crowded:.1f},"
            f" alone again {result.after:.1f} over {result.window_s:.0f} s each",
            f"  control    {control} samples/s in the same windows with no client: the crowded window kept"
            f" {100 * result.kept_rate:.0f}% of its rate",
            f"  received   {min(result.received)} to {max(result.received)} of the {result.streamed} samples"
            f" streamed while every client followed ({'none lost' if result.lossless else 'SOME LOST'})",
            f"  CPU        the lab {lab} cores in the three windows;"
            f" the clients' process {result.crowd_cores:.2f} cores",
        ]
    )


# -- the learning side ----------------------------------------------------------------------
def cmd_bench_evaluate(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.bench.evaluate import bench_evaluate

    result = in_scratch("jenga-bench-evaluate-", lambda tmp: bench_evaluate(tmp, budget=args.budget))
    return report(args, asdict(result), lambda: _evaluate_text(result))


def _evaluate_text(result: EvaluateBench) -> str:
    lines = [f"jenga bench evaluate: one cell per method, {result.budget} samples, whole games on 1 test tower"]
    lines += [
        f"  {rate.workers} worker(s): {rate.cells} cells in {rate.wall_s:.0f} s = {rate.cells_per_hour:.0f} cells/h"
        for rate in result.rates
    ]
    lines += [
        f"  {method:12s} fit {fit:6.1f} s, play {result.play_seconds[method]:6.1f} s a tower"
        for method, fit in result.fit_seconds.items()
    ]
    lines.append(f"  full curve ({result.full_cells} cells, 2 workers): about {result.full_curve_hours:.1f} h")
    return "\n".join(lines)


def _model_for_bench(spec: str) -> HMAModel:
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


def cmd_bench_inference(args: argparse.Namespace) -> int:
    from jenga_core.bench.inference import bench_inference
    from jenga_core.inference.mcmc import MCMCConfig

    model = _model_for_bench(args.model)
    pushes = _bench_pushes(args)
    cores = min(args.chains, os.cpu_count() or 1)
    mcmc = MCMCConfig(chains=args.chains, draws=args.draws, tune=args.tune, cores=cores, seed=args.seed)
    result = bench_inference(model.dynamics, pushes, mcmc=mcmc, max_steps=args.max_steps, seed=args.seed)
    return report(args, asdict(result), lambda: _inference_text(result))


def _inference_text(result: InferenceBench) -> str:
    return "\n".join(
        [
            f"jenga bench inference: {result.updates} updates over {result.pushes} recorded pushes (noisy),"
            f" window {result.window}",
            f"  exact   {result.exact_ms_median:9.3f} ms median, {result.exact_ms_p95:.3f} ms p95  (target < 2 ms)",
            f"  mcmc    {result.mcmc_ms_median:9.1f} ms median, {result.mcmc_ms_p95:.1f} ms p95"
            f"  ({result.chains} chains x {result.draws} draws, {result.tune} tune, {result.cores} cores;"
            f" first call {result.mcmc_first_s:.1f} s; paper 500 ms)",
            f"  TV distance {result.tv_mean:.4f} mean, {result.tv_max:.4f} max (target mean < 0.05)",
            f"  same most likely concept in {result.argmax_agreement:.0%} of updates",
        ]
    )


def cmd_bench_control(args: argparse.Namespace) -> int:
    from threadpoolctl import threadpool_limits

    from jenga_core.bench.control import bench_control
    from jenga_core.inference.exact import ExactInference

    model = _model_for_bench(args.model)
    with threadpool_limits(limits=1):
        result = bench_control(
            model.dynamics, ExactInference(model.dynamics), pushes=args.pushes, steps=args.steps, seed=args.seed
        )
    return report(args, asdict(result), lambda: _control_text(result))


def _control_text(result: ControlBench) -> str:
    return "\n".join(
        [
            f"jenga bench control: {result.decisions} decisions (exact inference + MPC), one thread",
            f"  {result.decisions_per_second:8.1f} decisions/s  (target >= 500; the paper's loop ran at 0.5 Hz)",
            f"  inference {result.inference_ms:6.2f} ms, MPC {result.mpc_ms:6.2f} ms a decision",
            f"  MPC: {result.samples} sequences x {result.horizon} steps,"
            f" {result.concepts_rolled_out:.2f} concepts rolled out on average",
        ]
    )
