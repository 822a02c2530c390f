"""The ament lint conventions (STYLE.md 13), checked with flake8 as configured in setup.cfg."""

from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parent.parent


def test_flake8_is_clean():
    proc = subprocess.run(
        [sys.executable, '-m', 'flake8', 'hvsa_control', 'hvsa_sim', 'test', 'benchmarks',
         'launch', 'setup.py'], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
