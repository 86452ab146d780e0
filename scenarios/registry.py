"""The built-in scenarios: one plain dict, name -> TOML file under ``scenarios/builtin``.

Adding a scenario = adding a file there and a line here; a test checks the two agree and
that every entry loads and validates.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

BUILTIN_DIR = Path(__file__).resolve().parent / "builtin"

BUILTIN: dict[str, Path] = {
    # The paper's simulations (Sec. IV-A), analytic plant; see DESIGN.md section 2.
    "paper-a": BUILTIN_DIR / "paper-a.toml",
    "paper-b": BUILTIN_DIR / "paper-b.toml",
    "paper-c": BUILTIN_DIR / "paper-c.toml",
    "paper-d": BUILTIN_DIR / "paper-d.toml",
    # Not the paper's: so that nothing gets tuned to four cases.
    "offset-pair": BUILTIN_DIR / "offset-pair.toml",
    "head-on-fast": BUILTIN_DIR / "head-on-fast.toml",
    "turn-back": BUILTIN_DIR / "turn-back.toml",
    # The MuJoCo twin (issue 5): initiations, balance, obstacles, the paper's experiment.
    "twin-sharp-turn": BUILTIN_DIR / "twin-sharp-turn.toml",
    "twin-ramp": BUILTIN_DIR / "twin-ramp.toml",
    "twin-obstacle": BUILTIN_DIR / "twin-obstacle.toml",
    "twin-slalom": BUILTIN_DIR / "twin-slalom.toml",
    "twin-circle": BUILTIN_DIR / "twin-circle.toml",
}


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every built-in scenario, in registry order."""
    out = []
    for name, path in BUILTIN.items():
        try:
            desc = str(tomllib.loads(path.read_text("utf-8")).get("description", ""))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            desc = f"(unreadable: {exc.__class__.__name__})"
        out.append((name, " ".join(desc.split())))
    return out
