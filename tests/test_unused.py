"""No unused definition in the shipped packages: vulture over them, at 60 % confidence.

Vulture's 60 % findings are every unused function, class, method, property, attribute and
variable it can name (90 % and up would only be unused imports and unreachable code, which
ruff already reports). The tests and benches are read as users of the packages (a reference
implementation used only by its test is not dead), but findings are reported only in the
packages. Framework callbacks and fields read by name from outside are in
``tests/vulture_whitelist.py``, each with its reason; route and validator decorators and
pydantic's ``model_config`` are ignored by pattern below."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fusion", "adapters", "service", "api_schema", "simulator")
USERS = ("tests", "bench")
WHITELIST = Path("tests") / "vulture_whitelist.py"
IGNORE_DECORATORS = ("@app.*", "@router.*", "@field_validator", "@model_validator", "@pytest.*")
IGNORE_NAMES = ("model_config",)


def unused(paths: tuple[str | Path, ...], root: Path = ROOT) -> list[str]:
    """Vulture's findings (``path:line: message``) over ``paths``, run in ``root``."""
    cmd = [
        sys.executable,
        "-m",
        "vulture",
        *map(str, paths),
        "--min-confidence",
        "60",
        "--ignore-decorators",
        ",".join(IGNORE_DECORATORS),
        "--ignore-names",
        ",".join(IGNORE_NAMES),
    ]
    run = subprocess.run(cmd, cwd=root, capture_output=True, text=True, check=False)
    assert run.returncode in (0, 3), run.stderr  # 3: found some
    return run.stdout.splitlines()


def test_no_unused_definitions() -> None:
    found = unused((*PACKAGES, *USERS, WHITELIST))
    ours = [ln for ln in found if ln.split("/", 1)[0] in PACKAGES]
    assert not ours, "unused definitions (delete them, or whitelist with a reason):\n" + "\n".join(
        ours
    )


def test_the_check_sees_a_new_unused_function(tmp_path: Path) -> None:
    pkg = tmp_path / "fusion"
    pkg.mkdir()
    (pkg / "mod.py").write_text(
        "def used() -> int:\n    return 1\n\n\ndef forgotten() -> int:\n    return 2\n\n\nused()\n"
    )
    found = unused(("fusion",), root=tmp_path)
    assert len(found) == 1 and "unused function 'forgotten'" in found[0], found
