"""``jenga science``: the science version and its digest (what
``tests/jenga_core/test_science.py`` holds it to)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from server.cli._common import command, json_flag, prepare_gl, report

if TYPE_CHECKING:
    from jenga_core.science import ScienceDigest


def add_commands(sub: Any) -> None:
    p = command(
        sub, "science", "the science version and the digest of a short fixed exploration, fit and game", cmd_science
    )
    json_flag(p, "print the whole digest as one JSON object")


def cmd_science(args: argparse.Namespace) -> int:
    """The science version and its digest (what ``tests/jenga_core/test_science.py`` holds it to)."""
    prepare_gl()
    from threadpoolctl import threadpool_limits

    from jenga_core.science import science_digest

    with threadpool_limits(limits=1):
        digest = science_digest()
    return report(args, digest.to_json(), lambda: _digest_text(digest))


def _digest_text(digest: ScienceDigest) -> str:
    import mujoco

    lines = [f"science version {digest.science_version} (MuJoCo {mujoco.__version__})"]
    for part, values in digest.parts.items():
        shown = ", ".join(f"{k} {v}" for k, v in values.items() if not isinstance(v, list))
        lines.append(f"  {part}: {shown}")
    lines.append("  (--json for the whole digest)")
    return "\n".join(lines)
