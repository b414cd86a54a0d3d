"""The README's fresh-machine commands stay true: CI runs them, and the main job works."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fresh_machine_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Fresh machine", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "README has no command block under 'Fresh machine'"
    return [ln.strip() for ln in block.group(1).splitlines() if ln.strip()]


def test_readme_has_install_run_and_test_commands_that_ci_uses():
    install, run, test = fresh_machine_commands()
    ci = (ROOT / ".ci" / "run").read_text()
    for step in install.split("&&"):
        assert step.strip() in ci, f"CI does not run the README's install step {step!r}"
    assert test in ci, "CI does not run the README's test command"
    assert run == "usv-companion --sitl"


def test_readme_main_job_runs_to_completion():
    """`usv-companion --sitl`, exactly as the README says (real time, 200 s path)."""
    _, run, _ = fresh_machine_commands()
    argv = shlex.split(run)
    exe = Path(sys.executable).with_name(argv[0])
    assert exe.exists(), f"console script {argv[0]} not installed next to {sys.executable}"
    p = subprocess.run([str(exe), *argv[1:], "--quiet"], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "completed                        True" in p.stdout
    m = re.search(r"rms_position_error_after_30s\s+([0-9.]+)", p.stdout)
    assert m and float(m.group(1)) < 0.25
