"""The ``jenga`` command line.

Every command that prints figures takes ``--json`` and then prints exactly one JSON object on
stdout; progress bars and messages go to stderr. Settings come from ``JENGA_`` environment
variables (:mod:`server.settings`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from server.ops.soak import SoakReading


def _prepare_gl() -> None:
    """MuJoCo reads MUJOCO_GL when first imported: set it from the settings before that."""
    os.environ.setdefault("MUJOCO_GL", get_settings().mujoco_gl)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _mm_list(text: str) -> tuple[float, ...]:
    """A comma list of finite millimetre values, e.g. ``0,5,-5``."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be numbers (mm) separated by commas, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"must be finite numbers (mm), got {text!r}")
    return values


def _jsonable(obj: Any) -> Any:
    """Turn dataclass dicts into JSON-safe values (NaN and infinities become null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def _emit_json(doc: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(_jsonable(doc), allow_nan=False) + "\n")


def _progress(total: int, desc: str, unit: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=False)


# -- explore -----------------------------------------------------------------------------
def scratch_dir(prefix: str) -> Any:
    """A temporary folder under the data folder (made first if it is not there yet), removed on
    exit: where benches and soaks keep their own databases and files."""
    import tempfile

    data = get_settings().data_dir
    data.mkdir(parents=True, exist_ok=True)
    return tempfile.TemporaryDirectory(prefix=prefix, dir=data)


def open_store() -> Any:
    from jenga_core.store.store import TrialStore

    return TrialStore.open(get_settings().database)


class BarMonitor:
    """A :class:`~jenga_core.experiments.monitor.Monitor` that shows a tqdm progress bar on stderr."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.bar: Any = None

    def opened(self, run_id: int, total: int, unit: str) -> None:
        self.bar = _progress(total, self.desc, unit)

    def advanced(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def phase(self, text: str, fraction: float = 0.0) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)

    def watch(self, sim: Any) -> None:
        return None

    def stepped(self, info: Any) -> None:
        return None

    def stop_requested(self) -> bool:
        return False

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_explore(args: argparse.Namespace) -> int:
    _prepare_gl()
    from jenga_core.experiments.explore import Exploration, ExploreRequest
    from jenga_core.game.records import save_runs, summarize

    try:
        request = ExploreRequest(towers=args.towers, seed=args.seed, max_pushes=args.max_pushes, workers=args.workers)
    except ValueError as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    seeds = request.tower_seeds
    params = request.params()
    store = open_store()
    exploration = Exploration(store, request)
    run_id = exploration.open(code_version=code_version())
    print(f"run {run_id}: exploring {args.towers} tower(s) from seed {args.seed}", file=sys.stderr)
    monitor = BarMonitor("exploring")
    try:
        runs = exploration.run(monitor)
    finally:
        monitor.close()
    summary = summarize(runs)
    if args.out is not None:
        save_runs(Path(args.out), runs, {"run_id": run_id, **params})
    doc = {"run_id": run_id, "database": get_settings().database, "seed": args.seed, "tower_seeds": seeds}
    doc |= asdict(summary)
    if args.out is not None:
        doc["run_file"] = str(args.out)
    if args.json:
        _emit_json(doc)
    else:
        print(f"run {run_id}: explored {summary.towers} tower(s) from seed {args.seed}")
        print(f"  pushes {summary.pushes}, samples {summary.samples}")
        print(f"  extractions {summary.extractions_placed} placed of {summary.extractions_tried} tried")
        print(f"  push ends {summary.push_ends}")
        print(f"  terminations {summary.terminations}")
        print(f"  movable fraction {summary.movable_fraction:.3f} (pushes moving their block 15 mm)")
        print(f"  {summary.samples_per_second:.1f} samples/s over {summary.wall_time:.1f} s")
    return 0


# -- runs / db ---------------------------------------------------------------------------
def _run_doc(info: Any) -> dict[str, Any]:
    doc = asdict(info)
    for key in ("created_at", "started_at", "ended_at"):
        doc[key] = None if doc[key] is None else doc[key].isoformat()
    for key in ("kind", "status", "session"):
        doc[key] = doc[key].value
    return doc


def _parse_param(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key, value


def cmd_runs_list(args: argparse.Namespace) -> int:
    from jenga_core.store.schema import RunKind, RunStatus

    store = open_store()
    runs = store.list_runs(
        kind=RunKind(args.kind) if args.kind else None,
        status=RunStatus(args.status) if args.status else None,
        params=dict(args.param or []),
        limit=args.limit,
        offset=args.offset,
    )
    if args.json:
        _emit_json({"runs": [_run_doc(r) for r in runs], "limit": args.limit, "offset": args.offset})
        return 0
    if not runs:
        print("no runs")
        return 0
    print(f"{'id':>6}  {'kind':<12} {'status':<12} {'seed':>6}  {'created (UTC)':<20} experiment")
    for r in runs:
        created = r.created_at.strftime("%Y-%m-%d %H:%M:%S")
        print(f"{r.id:>6}  {r.kind.value:<12} {r.status.value:<12} {r.seed!s:>6}  {created:<20} {r.experiment}")
    return 0


def cmd_runs_show(args: argparse.Namespace) -> int:
    from jenga_core.store.store import UnknownRunError

    store = open_store()
    try:
        info = store.get_run(args.id)
    except UnknownRunError as exc:
        print(f"jenga runs show: {exc}", file=sys.stderr)
        return 2
    n_samples = store.count_samples(args.id)
    doc = _run_doc(info) | {"samples": n_samples}
    if args.parquet is not None:
        doc["parquet"] = str(store.export_parquet(args.id, Path(args.parquet)))
    if args.json:
        _emit_json(doc)
        return 0
    print(f"run {info.id} ({info.kind.value}, {info.status.value}), experiment {info.experiment!r}")
    print(f"  seed {info.seed}, session {info.session.value}, code {info.code_version}")
    print(f"  created {info.created_at:%Y-%m-%d %H:%M:%S}, ended {info.ended_at or '-'}")
    print(f"  samples {n_samples}")
    if info.error:
        print(f"  error: {info.error}")
    for key, value in sorted(info.params.items()):
        text = json.dumps(value)
        print(f"  param {key} = {text[:100]}{'...' if len(text) > 100 else ''}")
    if args.parquet is not None:
        print(f"  samples written to {doc['parquet']}")
    return 0


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from jenga_core.store.engine import current_revision, head_revision, make_engine, upgrade

    url = get_settings().database
    engine = make_engine(url)
    before = current_revision(engine)
    upgrade(engine)
    doc = {"database": url, "from": before, "to": current_revision(engine), "head": head_revision()}
    if args.json:
        _emit_json(doc)
    else:
        print(f"{url}: schema {before or '(new)'} -> {doc['to']}")
    return 0


# -- tower stats -------------------------------------------------------------------------
def cmd_tower_stats(args: argparse.Namespace) -> int:
    _prepare_gl()
    import numpy as np

    from jenga_core.experiments.monitor import run_in_order
    from jenga_core.game.movability import ProbeConfig, TowerStats, probe_tower

    config = ProbeConfig(drift_time=args.drift_time)
    seeds = list(range(args.seed, args.seed + args.towers))
    monitor = BarMonitor("probing towers")
    monitor.opened(0, args.towers, "tower")
    try:
        stats: list[TowerStats] = run_in_order(lambda s: probe_tower(s, config), seeds, args.workers, monitor)
    finally:
        monitor.close()
    fractions = np.array([s.movable_fraction for s in stats])
    drifts = np.array([s.drift for s in stats])
    by_layer = np.zeros(config.tower.layers - config.tower.untouchable_top_layers)
    for s in stats:
        for b in s.blocks:
            by_layer[b.layer] += b.movable
    by_layer /= 3 * len(stats)
    overall = {
        "towers": len(stats),
        "movable_fraction": float(fractions.mean()),
        "movable_fraction_sd": float(fractions.std(ddof=1)) if len(stats) > 1 else 0.0,
        "movable_blocks_per_tower": float(fractions.mean() * len(stats[0].blocks)),
        "target": {"movable_fraction": 0.47, "tolerance": 0.05, "max_drift_mm": 0.2},
        "unloaded_fraction": float(np.mean([s.unloaded_fraction for s in stats])),
        "drift_max_mm": float(np.nanmax(drifts) * 1e3) if np.isfinite(drifts).any() else None,
        "drift_time_s": config.drift_time,
        "movable_fraction_by_layer": by_layer.tolist(),
        "samples": int(sum(s.samples for s in stats)),
        "wall_time_s": float(sum(s.wall_time for s in stats)),
    }
    per_tower = [
        {
            "seed": s.seed,
            "movable_fraction": s.movable_fraction,
            "movable_blocks": int(sum(b.movable for b in s.blocks)),
            "unloaded_fraction": s.unloaded_fraction,
            "drift_mm": s.drift * 1e3,
        }
        for s in stats
    ]
    if args.json:
        doc: dict[str, Any] = {"overall": overall, "towers": per_tower}
        if args.blocks:
            doc["blocks"] = {str(s.seed): [asdict(b) for b in s.blocks] for s in stats}
        _emit_json(doc)
        return 0
    print(f"{'seed':>6} {'movable':>8} {'blocks':>7} {'unloaded':>9} {'drift mm':>9}")
    for row in per_tower:
        print(
            f"{row['seed']:>6} {row['movable_fraction']:>8.3f} {row['movable_blocks']:>7d}"
            f" {row['unloaded_fraction']:>9.3f} {row['drift_mm']:>9.4f}"
        )
    print(
        f"overall: movable {overall['movable_fraction']:.3f} +/- {overall['movable_fraction_sd']:.3f} "
        f"(target 0.47 +/- 0.05) over {len(stats)} towers; "
        f"max drift {overall['drift_max_mm']} mm over {config.drift_time:g} s (limit 0.2 mm)"
    )
    print("movable by layer (bottom first): " + " ".join(f"{v:.2f}" for v in by_layer))
    return 0


# -- render ------------------------------------------------------------------------------
def cmd_render(args: argparse.Namespace) -> int:
    _prepare_gl()
    import cv2

    from jenga_core.sim.blocks import TowerSpec
    from jenga_core.sim.render import CAMERAS, render
    from jenga_core.sim.tower import TowerSim

    if args.camera not in CAMERAS:
        print(f"jenga render: unknown camera {args.camera!r}; choose one of {', '.join(CAMERAS)}", file=sys.stderr)
        return 2
    sim = TowerSim(TowerSpec.sample(args.seed), settle_time=args.settle)
    image = render(sim, args.camera, args.width, args.height)
    out = Path(args.out or get_settings().renders_dir / f"tower_seed{args.seed}_{args.camera}.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image[:, :, ::-1]):
        print(f"jenga render: could not write {out}", file=sys.stderr)
        return 1
    doc = {"png": str(out), "seed": args.seed, "camera": args.camera, "width": args.width, "height": args.height}
    if args.json:
        _emit_json(doc)
    else:
        print(f"wrote {out} ({args.width}x{args.height}, camera {args.camera}, tower seed {args.seed})")
    return 0


# -- bench -------------------------------------------------------------------------------
def cmd_bench_sim(args: argparse.Namespace) -> int:
    _prepare_gl()
    from jenga_core.bench.sim import bench_sim

    bar = _progress(args.towers, "bench sim", "tower")
    result = bench_sim(args.towers, args.seed, on_tower=lambda: bar.update(1))
    bar.close()
    doc = asdict(result)
    if args.json:
        _emit_json(doc)
        return 0
    print(f"jenga bench sim: {args.towers} tower(s), seed {args.seed}, one core")
    print(f"  exploration loop     {result.samples_per_second:8.1f} samples/s  (target >= 30; paper 3.3)")
    print(f"  pushing only         {result.push_samples_per_second:8.1f} samples/s")
    print(f"  real-time factor     {result.real_time_factor:8.2f} x  (simulated s per wall s)")
    print(f"  physics steps        {result.steps_per_second:8.0f} steps/s at dt {result.timestep * 1e3:g} ms")
    print(
        f"  time split           push {result.push_share:.0%}, extract/place {result.extract_share:.0%},"
        f" other {result.other_share:.0%}"
    )
    print(f"  samples {result.samples}, pushes {result.pushes}, wall {result.wall_time:.1f} s")
    rest = result.rest
    print(
        f"  tower at rest        {rest.asleep_rest_steps_per_second:8.0f} steps/s asleep,"
        f" {rest.awake_rest_steps_per_second:.0f} awake ({rest.speedup:.0f} x; sleeping islands)"
    )
    print(
        f"  settling in a game   {rest.asleep_settle_wall:8.2f} s asleep, {rest.awake_settle_wall:.2f} s awake"
        f" ({rest.settle_speedup:.1f} x; {rest.settles} settles of a {rest.game_pushes}-push game,"
        f" {rest.asleep_settle_waited:.1f} and {rest.awake_settle_waited:.1f} s simulated)"
    )
    return 0


def cmd_bench_perception(args: argparse.Namespace) -> int:
    _prepare_gl()
    import torch

    from jenga_core.bench.perception import LOST_MM, bench_perception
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
    doc = asdict(result)
    if args.json:
        _emit_json(doc)
        return 0
    print(
        f"jenga bench perception: {result.pushes} pushes ({', '.join(result.blocks)}) of tower {result.seed},"
        f" {result.frames} frames from the rig camera"
    )
    print("  pushed block's pose error, median along the push (start / middle / end / all); target < 2 mm, < 3 deg;")
    print("  segmenters: MuJoCo's exact masks (the tracker alone), the OpenCV baseline, the learned net; one thread")
    for name, f in result.figures.items():
        print(
            f"  {name:14s} {f.start_mm:5.2f} / {f.middle_mm:5.2f} / {f.end_mm:5.2f} / {f.all_mm:5.2f} mm"
            f"   {f.all_deg:5.2f} deg   (best frame alone {f.argmax_all_mm:5.2f} mm)"
        )
        print(
            f"  {'':14s} instance IoU {f.push_iou:.2f} on the push frames, {f.synthetic_iou:.2f} on synthetic;"
            f" {f.ms_per_frame:.0f} ms a frame (target < 100)"
        )
        print(
            f"  {'':14s} lost (end > {LOST_MM:g} mm) {f.lost_pushes}/{result.pushes} pushes, worst end"
            f" {f.worst_end_mm:.1f} mm, {f.recoveries} recovered frames; camera alone: {f.camera_only_all_mm:.2f} mm,"
            f" lost {f.camera_only_lost_pushes}/{result.pushes}, worst end {f.camera_only_worst_end_mm:.1f} mm"
        )
    return 0


def cmd_bench_store(args: argparse.Namespace) -> int:
    from jenga_core.bench.store import bench_store

    result = bench_store(samples=args.samples, runs=args.runs, folder=get_settings().data_dir)
    if args.json:
        _emit_json(asdict(result))
        return 0
    print(f"jenga bench store: {result.database}")
    print(
        f"  insert   {result.insert_samples_per_second:10.0f} samples/s  ({result.samples} samples,"
        " one transaction a push; target >= 50,000)"
    )
    print(f"  read     {result.read_seconds:10.3f} s for {result.read_samples} samples as arrays (target < 0.5 s)")
    print(
        f"  list     {result.list_ms_median:10.2f} ms median, {result.list_ms_p95:.2f} ms p95,"
        f" filtered and paged over {result.runs} runs (target < 20 ms)"
    )
    return 0


def cmd_bench_server(args: argparse.Namespace) -> int:
    _prepare_gl()

    from server.ops.bench import bench_server

    with scratch_dir("jenga-bench-server-") as tmp:
        result = bench_server(Path(tmp), runs=args.runs, window_s=args.window)
    if args.json:
        _emit_json(asdict(result))
        return 0
    print("jenga bench server (127.0.0.1, this machine)")
    print(
        f"  pose to viser client  p50 {result.pose_latency_p50_ms:6.1f} ms  p95 {result.pose_latency_p95_ms:6.1f} ms"
        f"  max {result.pose_latency_max_ms:6.1f} ms ({result.pose_received}/{result.pose_frames} frames;"
        " target p95 < 100 ms)"
    )
    print(
        f"  GET /api/v1/runs      p50 {result.rest_p50_ms:6.1f} ms  p95 {result.rest_p95_ms:6.1f} ms"
        f" over {result.runs_in_database} runs, {result.rest_requests} requests (target p95 < 20 ms)"
    )
    print(
        f"    sorted by a summary, filtered on config.max_pushes: p50 {result.rest_sorted_p50_ms:6.1f} ms"
        f"  p95 {result.rest_sorted_p95_ms:6.1f} ms (target p95 <= 20 ms)"
    )
    for rate in result.session_rates:
        each = ", ".join(f"{r:.1f}" for r in rate.samples_per_second)
        print(f"  {rate.sessions} session(s) side by side: {each} samples/s each over {rate.window_s:.0f} s")
    print(
        f"  sessions at full rate: {result.full_rate_sessions}"
        f" (each keeping {100 * result.full_rate_fraction:.0f}% of one session's rate)"
    )
    return 0


def cmd_bench_streams(args: argparse.Namespace) -> int:
    _prepare_gl()

    from server.ops.bench import bench_streams

    with scratch_dir("jenga-bench-streams-") as tmp:
        result = bench_streams(Path(tmp), clients=args.clients, window_s=args.window)
    if args.json:
        _emit_json({**asdict(result), "kept_rate": result.kept_rate, "lossless": result.lossless})
        return 0 if result.lossless else 1
    print(f"jenga bench streams: one session exploring, {result.clients} clients (127.0.0.1, this machine)")
    print(
        f"  samples/s  alone {result.before:.1f}, with {result.clients} streams {result.crowded:.1f},"
        f" alone again {result.after:.1f} over {result.window_s:.0f} s each"
    )
    control = ", ".join(f"{r:.1f}" for r in result.control)
    print(
        f"  control    {control} samples/s in the same windows with no client: the crowded window kept"
        f" {100 * result.kept_rate:.0f}% of its rate"
    )
    print(
        f"  received   {min(result.received)} to {max(result.received)} of the {result.streamed} samples"
        f" streamed while every client followed ({'none lost' if result.lossless else 'SOME LOST'})"
    )
    lab = ", ".join(f"{c:.2f}" for c in result.server_cores)
    print(f"  CPU        the lab {lab} cores in the three windows; the clients' process {result.crowd_cores:.2f} cores")
    return 0 if result.lossless else 1


def cmd_serve(args: argparse.Namespace) -> int:
    _prepare_gl()
    from server.access import is_loopback
    from server.app import create_app
    from server.serving import serve_forever

    base = get_settings()
    settings = base.model_copy(
        update={"host": args.host or base.host, "port": base.port if args.port is None else args.port}
    )
    if not is_loopback(settings.host):
        if settings.token is None:
            raise SystemExit(
                f"jenga: binding {settings.host} would open the lab to that network: set JENGA_TOKEN (16 characters"
                " or more) and clients must send it (Authorization: Bearer <token>; a browser opens /?token=<token>)"
            )
        print(
            f"jenga: {settings.host}: every request needs the token; the live viewers stay on 127.0.0.1"
            " (reach them through an SSH tunnel)",
            file=sys.stderr,
        )
    print(
        f"Jenga Lab on http://{settings.host}:{settings.port} (dashboard /, API /api/v1, OpenAPI /docs), "
        f"database {settings.database}",
        file=sys.stderr,
    )
    try:
        serve_forever(create_app(settings), settings.host, settings.port)
    except OSError as exc:
        raise SystemExit(f"jenga: {exc.strerror or exc}") from exc
    return 0


def _soak_progress(reading: SoakReading) -> None:
    print(
        f"  {reading.seconds / 60:6.1f} min  {reading.rss_mb:7.1f} MB  {reading.samples} samples,"
        f" {reading.jobs_ended} jobs ended, {reading.requests} requests, {reading.errors} errors",
        file=sys.stderr,
        flush=True,
    )


def cmd_soak(args: argparse.Namespace) -> int:
    _prepare_gl()

    from server.ops.memory import allocator
    from server.ops.soak import soak

    print(
        f"jenga soak: {args.sessions} sessions exploring, {args.clients} clients, {args.minutes:g} min,"
        f" {args.keep_jobs} ended jobs held, allocator {allocator()}",
        file=sys.stderr,
    )
    with scratch_dir("jenga-soak-") as tmp:
        result = soak(
            Path(tmp),
            sessions=args.sessions,
            clients=args.clients,
            seconds=60 * args.minutes,
            keep_jobs=args.keep_jobs,
            max_pushes=args.max_pushes,
            progress=_soak_progress,
        )
    doc = {
        **asdict(result),
        "memory_settled": result.memory_settled,
        "growth_mb_per_minute": result.growth_mb_per_minute,
    }
    if args.json:
        _emit_json(doc)
        return 0 if result.errors == 0 and result.samples_lost == 0 else 1
    print(f"  throughput     {result.samples_per_second:.1f} samples/s over {result.seconds:.0f} s")
    print("  per session    " + ", ".join(f"{r:.1f}" for r in result.per_session_samples_per_second) + " samples/s")
    print(f"  jobs           {result.jobs_finished} finished, {result.jobs_failed} failed")
    print(f"  clients        {result.requests} requests, {result.stream_drops} streams dropped mid-way")
    print(f"  errors         {result.errors}" + (f" e.g. {result.error_examples[0]}" if result.errors else ""))
    print(f"  samples lost   {result.samples_lost}")
    mem = result.rss_mb
    print(
        f"  memory         {mem[0]:.0f} MB -> {mem[(len(mem) - 1) * 2 // 3]:.0f} -> {mem[-2]:.0f} MB"
        f" ({'settled' if result.memory_settled else 'still growing'}), {mem[-1]:.0f} MB once the jobs were cancelled"
    )
    growth = ", ".join(f"{g:+.1f}" for g in result.growth_mb_per_minute)
    print(f"  growth         {growth} MB a minute over each third (allocator {result.allocator})")
    return 0 if result.errors == 0 and result.samples_lost == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jenga", description="Jenga Lab: see, feel, act.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("explore", help="run the base exploration policy on random towers")
    p.add_argument("--towers", type=_positive_int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=_positive_int, default=1, help="towers simulated side by side")
    p.add_argument("--max-pushes", type=_positive_int, default=None, help="stop each tower after this many pushes")
    p.add_argument("--out", type=Path, default=None, help="also write a run file (.json.gz)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_explore)

    p = sub.add_parser("serve", help="the lab server: dashboard, REST API, live viewers")
    p.add_argument("--host", default=None, help="address to bind (default JENGA_HOST, 127.0.0.1)")
    p.add_argument("--port", type=_positive_int, default=None, help="port (default JENGA_PORT, 8000)")
    p.set_defaults(func=cmd_serve)

    _add_store_commands(sub)
    _add_sim_commands(sub)
    from server.learning_cli import add_commands

    add_commands(sub)
    return parser


def _add_store_commands(sub: Any) -> None:
    runs = sub.add_parser("runs", help="runs in the trial database").add_subparsers(dest="runs_command", required=True)
    p = runs.add_parser("list", help="runs, newest first")
    p.add_argument("--kind", choices=["exploration", "training", "game", "evaluation"])
    p.add_argument("--status", choices=["queued", "running", "finished", "failed", "cancelled", "interrupted"])
    p.add_argument("--param", type=_parse_param, action="append", help="KEY=VALUE (JSON value), repeatable")
    p.add_argument("--limit", type=_positive_int, default=20)
    p.add_argument("--offset", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_runs_list)
    p = runs.add_parser("show", help="one run")
    p.add_argument("id", type=int)
    p.add_argument("--parquet", type=Path, default=None, help="export the run's samples to this Parquet file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_runs_show)

    dbp = sub.add_parser("db", help="the trial database").add_subparsers(dest="db_command", required=True)
    p = dbp.add_parser("upgrade", help="run the schema migrations")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_db_upgrade)


def _add_sim_commands(sub: Any) -> None:
    tower = sub.add_parser("tower", help="tower statistics").add_subparsers(dest="tower_command", required=True)
    p = tower.add_parser("stats", help="movable fraction and standing drift of random towers")
    p.add_argument("--towers", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--drift-time", type=float, default=10.0, help="simulated seconds left alone (0 skips)")
    p.add_argument("--blocks", action="store_true", help="with --json: every block's probe too")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_tower_stats)

    p = sub.add_parser("render", help="write a PNG of a tower")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--camera", default="corner")
    p.add_argument("--width", type=_positive_int, default=640)
    p.add_argument("--height", type=_positive_int, default=480)
    p.add_argument("--settle", type=float, default=1.0, help="simulated seconds to settle first")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("soak", help="sessions exploring side by side under clients reading the API and streams")
    p.add_argument("--sessions", type=_positive_int, default=4)
    p.add_argument("--clients", type=_positive_int, default=20)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument(
        "--keep-jobs", type=_positive_int, default=10, help="ended jobs the lab holds (JENGA_KEEP_JOBS; default 10)"
    )
    p.add_argument("--max-pushes", type=_positive_int, default=None, help="each exploration job stops after this many")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_soak)
    _add_bench_commands(sub)


def _add_bench_commands(sub: Any) -> None:
    bench = sub.add_parser("bench", help="benchmarks").add_subparsers(dest="bench_command", required=True)
    p = bench.add_parser("sim", help="push samples per second of the exploration loop, one core")
    p.add_argument("--towers", type=_positive_int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_sim)
    p = bench.add_parser("perception", help="pose error of pushed blocks from the rig camera, IoU, ms a frame")
    p.add_argument("--seed", type=int, default=0, help="the tower")
    p.add_argument("--pushes", type=_positive_int, default=3)
    p.add_argument("--steps", type=_positive_int, default=30, help="samples a push at most")
    p.add_argument(
        "--offsets",
        type=_mm_list,
        default=(0.0,),
        help="contact locations to push each block at, mm across the face from its centre"
        " (comma list; clipped to what the fingertip can reach)",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_perception)
    p = bench.add_parser("store", help="trial database insert, read-back and query speed")
    p.add_argument("--samples", type=_positive_int, default=100_000)
    p.add_argument("--runs", type=_positive_int, default=10_000)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_store)
    p = bench.add_parser("server", help="pose latency to viser, REST latency over 10,000 runs, sessions side by side")
    p.add_argument("--runs", type=_positive_int, default=10_000)
    p.add_argument("--window", type=float, default=20.0, help="seconds each session count is measured")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_server)
    p = bench.add_parser("streams", help="a session's rate while a hundred clients follow its event stream")
    p.add_argument("--clients", type=_positive_int, default=100)
    p.add_argument("--window", type=float, default=20.0, help="seconds of each measurement window")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_streams)
    from server.learning_cli import add_bench_commands

    add_bench_commands(bench)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "drift_time", 0.0) < 0:
        parser.error("--drift-time must be zero or more")
    result: int = args.func(args)
    return result


if __name__ == "__main__":
    raise SystemExit(main())
