"""What the ``jenga`` commands share: building a command's parser (each flag's help with its
default), printing a result (one JSON object with ``--json``, else its own text), progress
bars on stderr, the settings' MuJoCo GL, the trial database, scratch folders and the models
and training data several commands read.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from server.settings import get_settings

if TYPE_CHECKING:
    from jenga_core.models.transitions import TransitionSet
    from jenga_core.store.store import TrialStore

T = TypeVar("T")

Command = Callable[[argparse.Namespace], int]
"""A command: the parsed arguments to its exit status."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each flag's help followed by its default, except where there is none to say: a switch
    (no value), a default of None (the help says what then) or a help that names it already."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.nargs == 0 or action.default is None:
            return action.help
        return super()._get_help_string(action)


def command(sub: Any, name: str, summary: str, func: Command) -> argparse.ArgumentParser:
    """A subcommand ``name`` of the subparsers ``sub``, running ``func``."""
    parser: argparse.ArgumentParser = sub.add_parser(
        name, help=summary, description=summary, formatter_class=HelpFormatter
    )
    parser.set_defaults(func=func)
    return parser


def group(sub: Any, name: str, summary: str) -> Any:
    """A command group ``name`` (``jenga runs``, ``jenga bench``, ...): its subparsers."""
    parser = sub.add_parser(name, help=summary, description=summary, formatter_class=HelpFormatter)
    return parser.add_subparsers(dest=f"{name}_command", required=True)


def json_flag(parser: argparse.ArgumentParser, summary: str = "print the result as one JSON object on stdout") -> None:
    parser.add_argument("--json", action="store_true", help=summary)


def report(args: argparse.Namespace, doc: Mapping[str, Any], text: Callable[[], str], code: int = 0) -> int:
    """Print a command's result, ``doc`` as one JSON object on stdout with ``--json``, else
    ``text()``; return ``code``, the exit status either way."""
    if args.json:
        emit_json(doc)
    else:
        print(text())
    return code


def jsonable(obj: Any) -> Any:
    """Turn dataclass dicts into JSON-safe values (NaN and infinities become null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    return obj


def emit_json(doc: Mapping[str, Any]) -> None:
    sys.stdout.write(json.dumps(jsonable(dict(doc)), allow_nan=False) + "\n")


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def prepare_gl() -> None:
    """MuJoCo reads MUJOCO_GL when first imported: set it from the settings before that."""
    os.environ.setdefault("MUJOCO_GL", get_settings().mujoco_gl)


def progress(total: int, desc: str, unit: str) -> Any:
    """A tqdm progress bar on stderr."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=False)


class BarMonitor:
    """A :class:`~jenga_core.experiments.monitor.Monitor` that shows a tqdm progress bar on stderr."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.bar: Any = None

    def opened(self, run_id: int, total: int, unit: str) -> None:
        self.bar = progress(total, self.desc, unit)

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

    def believed(self, loose: Any) -> None:
        return None

    def stop_requested(self) -> bool:
        return False

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def in_scratch(prefix: str, run: Callable[[Path], T]) -> T:
    """``run`` on a fresh folder under the data folder (made first if it is not there yet),
    removed after: where benches and soaks keep their own databases and files."""
    data = get_settings().data_dir
    data.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=prefix, dir=data) as tmp:
        return run(Path(tmp))


def open_store() -> TrialStore:
    from jenga_core.store.store import TrialStore

    return TrialStore.open(get_settings().database)


def resolve_model(store: TrialStore, spec: str) -> Path:
    """A model folder from ``--model``: a training run id, or a folder path ('shipped': data/)."""
    from jenga_core.experiments.players import model_folder
    from jenga_core.store.store import StoreError

    try:
        return model_folder(store, spec, get_settings().shipped_model)[0]
    except StoreError as exc:
        raise SystemExit(f"jenga: {exc}") from exc


def transitions(store: TrialStore, runs: list[int] | None, samples: int | None) -> tuple[TransitionSet, list[int]]:
    """The training data of ``--runs`` (None: every finished exploration), its first ``samples``."""
    from jenga_core.experiments.train import training_data
    from jenga_core.store.store import StoreError

    try:
        return training_data(store, tuple(runs) if runs else None, samples)
    except StoreError as exc:
        raise SystemExit(f"jenga: {exc}") from exc
