"""The ament lint conventions (STYLE.md 13) with flake8, and the type annotations with mypy."""

from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parent.parent


def test_flake8_is_clean():
    proc = subprocess.run(
        [sys.executable, '-m', 'flake8', 'hvsa_control', 'hvsa_sim', 'test', 'benchmarks',
         'launch', 'setup.py'], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_is_clean():
    proc = subprocess.run(
        [sys.executable, '-m', 'mypy', '--ignore-missing-imports', '--no-error-summary',
         'hvsa_control', 'hvsa_sim'], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
