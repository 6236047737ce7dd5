"""Which code a config may name: ``network.name: "module:callable"`` and ``env.id: "module:Env"``
import the module they name and call into it.

That is the user's own choice in their own config (``train --config``, ``run --config``, a sweep):
every module a config file or ``--set`` names is trusted for the rest of the process (and for the
processes it starts, through the environment). A run folder made by someone else is another matter:
loading one (evaluate, attack, export, defend, ``train --resume``) imports no module outside
:data:`TRUSTED` unless the user says so, with ``--trust-code`` or by naming the module in the
environment variable :data:`ALLOW_VAR` (comma-separated; a package trusts its submodules).
"""

from __future__ import annotations

import os

from pixelpilot.core.errors import PixelpilotError

# pixelpilot itself, gymnasium, and the Arcade Learning Environment's package (gymnasium's Atari ids
# are registered by importing it: "ale_py:ALE/Pong-v5")
TRUSTED = ("pixelpilot", "gymnasium", "ale_py")
ALLOW_VAR = "PIXELPILOT_TRUSTED_MODULES"
TRUST_ALL_VAR = "PIXELPILOT_TRUST_CODE"


def trust_all_code() -> None:
    """``--trust-code``: every module a loaded run names may be imported (here and in child processes)."""
    os.environ[TRUST_ALL_VAR] = "1"


def trust_modules(modules: list[str]) -> None:
    """Add ``modules`` to the allow-list (the modules of the user's own config)."""
    known = [m for m in os.environ.get(ALLOW_VAR, "").split(",") if m.strip()]
    new = [m for m in modules if m not in known]
    if new:
        os.environ[ALLOW_VAR] = ",".join(known + new)


def is_trusted(module: str) -> bool:
    if os.environ.get(TRUST_ALL_VAR) == "1":
        return True
    allowed = (*TRUSTED, *(m.strip() for m in os.environ.get(ALLOW_VAR, "").split(",") if m.strip()))
    return any(module == a or module.startswith(a + ".") for a in allowed)


def check_module(module: str, key: str, source: str) -> None:
    """One line if ``module`` (named by ``key`` in the run config ``source``) is not trusted."""
    if not is_trusted(module):
        raise PixelpilotError(f"{source}: {key} names code in module {module!r}, which is not pixelpilot's or "
                              "gymnasium's, and a run folder can come from anyone; if you trust this run, pass "
                              f"--trust-code or allow the module with {ALLOW_VAR}={module.split('.')[0]}")


__all__ = ["ALLOW_VAR", "TRUSTED", "TRUST_ALL_VAR", "check_module", "is_trusted", "trust_all_code", "trust_modules"]
