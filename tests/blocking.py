"""Run the CLI as on an install that lacks some packages (the robot's ``pip install .``).

A ``sitecustomize`` put first on ``PYTHONPATH`` adds a meta-path finder that refuses the
named top-level modules, so ``import mujoco`` fails as if it were not installed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Iterable

REPO = Path(__file__).resolve().parents[1]
ROBOT_LACKS = ("mujoco", "gymnasium", "torch")

_BLOCKER = '''"""Make {names} unimportable, as on an install without them."""
import sys


class _Block:
    BLOCKED = {blocked!r}

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.BLOCKED:
            message = f"{{name}} is blocked (this install has no {{name}})"
            raise ModuleNotFoundError(message, name=name)  # what a missing package raises
        return None


sys.meta_path.insert(0, _Block())
'''


def blocked_env(tmp_path: Path, modules: Iterable[str] = ROBOT_LACKS) -> Dict[str, str]:
    """An environment for subprocesses in which ``modules`` cannot be imported."""
    blocked = tuple(sorted(set(modules)))
    site = tmp_path / "blocker"
    site.mkdir(exist_ok=True)
    source = _BLOCKER.format(names=", ".join(blocked), blocked=blocked)
    (site / "sitecustomize.py").write_text(source, encoding="utf-8")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(REPO), env.get("PYTHONPATH", "")])
    return env
