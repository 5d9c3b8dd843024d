"""``jenga play`` (games on unseen towers, recorded) and ``jenga calibrate`` (a robot
driver's estimate errors: the observation noise its games assume)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import (
    BarMonitor,
    command,
    json_flag,
    open_store,
    positive_int,
    prepare_gl,
    progress,
    report,
    resolve_model,
)
from server.cli.figures import table1_text
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.robot.calibrate import DriverCalibration


def add_commands(sub: Any) -> None:
    p = command(sub, "play", "play games on unseen towers with a trained HMA model; recorded", cmd_play)
    p.add_argument(
        "--model",
        required=True,
        help="training run id, a model folder, 'shipped'; or no model: 'oracle' (perfect knowledge of the simulated "
        "tower) or 'exploration' (the paper's base exploration policy)",
    )
    p.add_argument("--towers", type=positive_int, default=1, help="games, one a test tower")
    p.add_argument("--seed", type=int, default=None, help="seed of the test towers (default: 1000)")
    p.add_argument("--workers", type=positive_int, default=1, help="games played side by side")
    p.add_argument("--max-pushes", type=positive_int, default=None, help="stop each game after this many pushes")
    p.add_argument("--noise", action="store_true", help="the controller observes with sensor noise")
    p.add_argument(
        "--robot",
        nargs="?",
        const="emulated",
        default=None,
        metavar="DRIVER",
        help="play through this robot driver (emulated when named alone) as a robot session does; recorded as"
        " robot runs",
    )
    p.add_argument(
        "--inference",
        choices=["window", "hmm"],
        default="window",
        help="concept inference: the exact engine over a window or the HMM filter over the push",
    )
    p.add_argument(
        "--retract-threshold",
        type=float,
        default=None,
        help="retract when P(no move) exceeds this (default: HMAConfig's)",
    )
    p.add_argument(
        "--retract-steps",
        type=positive_int,
        default=None,
        help="...for this many steps in a row (default: HMAConfig's)",
    )
    p.add_argument(
        "--no-expected-max", dest="expected_max", action="store_false", help="skip probing each tower's movable blocks"
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="also let the oracle play each tower: its score is the ceiling beside the static expected maximum",
    )
    p.add_argument(
        "--choice",
        choices=("random", "belief"),
        default="random",
        help="how each game picks its blocks: the paper's random draw, or by the tower belief of the model "
        "folder's tower_belief.json (jenga fit-belief)",
    )
    p.add_argument(
        "--min-loose",
        type=float,
        default=None,
        help="with --choice belief: end the game when no untried block's P(loose) reaches this "
        "(default: BeliefChoiceConfig's)",
    )
    p.add_argument(
        "--info-weight",
        type=float,
        default=None,
        help="with --choice belief: weight (per nat) on what a push teaches about its layer "
        "(default: BeliefChoiceConfig's)",
    )
    p.add_argument(
        "--fragile-weight",
        type=float,
        default=None,
        help="with --choice belief: what a push that balances the tower on one line costs in P(loose) "
        "(default: BeliefChoiceConfig's)",
    )
    p.add_argument(
        "--ignore-risk",
        action="store_true",
        help="with --choice belief: order by P(loose) alone, not by P(loose) (1 - risk) / risk",
    )
    p.add_argument("--belief", type=Path, default=None, help="the tower belief file (default: the model folder's)")
    json_flag(p)

    p = command(
        sub,
        "fit-belief",
        "fit the tower belief (which blocks of a layer are loose together) from exploration runs",
        cmd_fit_belief,
    )
    p.add_argument("--runs", type=int, nargs="+", required=True, help="exploration run ids")
    p.add_argument("--pushes", type=positive_int, default=None, help="fit on the first N pushes only")
    p.add_argument("--out", type=Path, required=True, help="the file, or a model folder (its tower_belief.json)")
    json_flag(p)

    p = command(
        sub,
        "calibrate",
        "measure a robot driver's estimate errors on calibration towers: its games' observation noise",
        cmd_calibrate,
    )
    p.add_argument("--robot", default="emulated", metavar="DRIVER", help="the driver")
    p.add_argument("--towers", type=int, nargs="*", default=None, help="calibration tower seeds (default: 999 998 997)")
    p.add_argument("--steps", type=positive_int, default=30, help="samples a push at most")
    p.add_argument("--out", type=Path, default=None, help="file (default: JENGA_ROBOT_CALIBRATION_DIR/<driver>.json)")
    json_flag(p)


def cmd_play(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.control.hma import HMAConfig
    from jenga_core.experiments.play import PLAY_SEED, Games, PlayRequest
    from jenga_core.experiments.players import player_for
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
    weights = (args.min_loose, args.info_weight, args.fragile_weight)
    if args.choice == "random" and (any(w is not None for w in weights) or args.belief or args.ignore_risk):
        raise SystemExit(
            "jenga: --min-loose, --info-weight, --fragile-weight, --ignore-risk and --belief go with --choice belief"
        )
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
            choice=args.choice,
            choice_config=_choice_config(args),
            belief_file=args.belief,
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
    return _report_games(args, run_id, folder or player, request.params()["tower_seeds"], results)


def _choice_config(args: argparse.Namespace) -> Any:
    """The belief chooser's settings of the command line (BeliefChoiceConfig's defaults)."""
    from jenga_core.game.belief_choice import BeliefChoiceConfig

    base = BeliefChoiceConfig()
    return BeliefChoiceConfig(
        info_weight=base.info_weight if args.info_weight is None else args.info_weight,
        min_loose=base.min_loose if args.min_loose is None else args.min_loose,
        fragile_weight=base.fragile_weight if args.fragile_weight is None else args.fragile_weight,
        weigh_risk=not args.ignore_risk,
    )


def cmd_fit_belief(args: argparse.Namespace) -> int:
    from jenga_core.experiments.belief_fit import fit_belief
    from jenga_core.game.tower_belief import FILE_NAME, PATTERNS
    from jenga_core.store.store import StoreError

    store = open_store()
    out = args.out / FILE_NAME if args.out.is_dir() else args.out
    try:
        model = fit_belief(store, args.runs, pushes=args.pushes)
    except (ValueError, StoreError) as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    model.save(out)
    loose = model.probs @ PATTERNS
    doc = {
        "path": str(out),
        "runs": args.runs,
        "layers_seen": model.layers_seen,
        "pushes_seen": model.pushes_seen,
        "error": model.error,
        "log_likelihood": model.log_likelihood,
        "band": model.band,
        "patterns": ["".join("L" if f else "s" for f in p) for p in PATTERNS],
        "probs": model.probs.tolist(),
        "p_loose": loose.tolist(),
        "risk": model.risk.tolist(),
    }

    def text() -> str:
        lines = [
            f"tower belief {out}: {model.layers_seen} layers, {model.pushes_seen} pushes of runs {args.runs}; "
            f"push error {model.error:.3f}, log-likelihood {model.log_likelihood:.3f} a push",
            "P(loose) of left, middle, right by the load on the layer (layers of blocks above):",
        ]
        for b, row in enumerate(loose):
            risk = f"  (a push's fall risk {model.risk[b]:.3f})" if len(model.risk) else ""
            lines.append(
                f"  load {b * model.band:2d}-{(b + 1) * model.band - 1:2d}: "
                + "  ".join(f"{v:.2f}" for v in row)
                + risk
            )
        return "\n".join(lines)

    return report(args, doc, text)


def _report_games(
    args: argparse.Namespace, run_id: int, folder: Path | str, seeds: list[int], results: list[Any]
) -> int:
    from jenga_core.experiments.summary import games_summary

    doc: dict[str, Any] = {"run_id": run_id, "model": str(folder), **games_summary(results)}
    doc["tower_seeds"] = seeds
    return report(args, doc, lambda: _games_text(run_id, folder, results, doc))


def _games_text(run_id: int, folder: Path | str, results: list[Any], doc: dict[str, Any]) -> str:
    from jenga_core.game.play import table1_counts

    games = [g for g, _ in results]
    mean, (lo, hi), exp_mean = doc["score_mean"], doc["score_ci95"], doc["expected_max_mean"]
    lines = [f"run {run_id}: {len(games)} game(s) with {folder}"]
    for g, e in results:
        ceiling = "unknown" if e is None else e
        oracle = "" if g.oracle_max is None else f", oracle {g.oracle_max}"
        lines.append(
            f"  tower {g.tower_seed}: {g.score} consecutive extractions (max {ceiling}{oracle}), {g.termination.value}"
        )
    ceiling_mean = "unknown" if exp_mean is None else f"{exp_mean:.1f}"
    lines.append(f"  mean {mean:.2f}, 95% interval [{lo:.2f}, {hi:.2f}]; expected maximum {ceiling_mean}")
    if doc["fraction_of_max"] is not None:
        line = f"  {100 * doc['fraction_of_max']:.1f}% of the expected maximum"
        if doc["fraction_of_oracle"] is not None:
            line += f", {100 * doc['fraction_of_oracle']:.1f}% of the oracle's score ({doc['oracle_max_mean']:.1f})"
        lines.append(line)
    lines.append(f"  {doc['clean_endings']} of {len(games)} games ended without a drop or a topple")
    lines.append(table1_text(table1_counts(games)))
    return "\n".join(lines)


def cmd_calibrate(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.experiments.observation import segmenter_factory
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
    bar = progress(per_tower * len(towers), "calibrating", "push")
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
    doc = {**calibration.to_json(), "file": str(out)}
    return report(args, doc, lambda: _calibration_text(args.robot, how["segmenter"], calibration, out))


def _calibration_text(driver: str, segmenter: str, calibration: DriverCalibration, out: Path) -> str:
    return "\n".join(
        [
            f"driver {driver}, segmenter {segmenter}: estimate - truth",
            calibration.table(),
            f"written to {out}; robot sessions through {driver} now assume this observation noise",
        ]
    )
