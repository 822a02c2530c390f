"""Package layering: hvsa_sim may use hvsa_control, never the other way round."""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parent.parent
#: Modules allowed to import hvsa_sim: none.
PENDING: set[str] = set()


def _imported_modules(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return found


def test_hvsa_control_never_imports_hvsa_sim():
    offenders = {}
    for path in sorted((REPO / 'hvsa_control').rglob('*.py')):
        rel = path.relative_to(REPO).as_posix()
        sim = sorted(m for m in _imported_modules(path) if m.split('.')[0] == 'hvsa_sim')
        if sim and rel not in PENDING:
            offenders[rel] = sim
    assert offenders == {}, f'hvsa_control modules importing hvsa_sim: {offenders}'


def test_the_controller_half_of_a_scenario_loads_without_hvsa_sim():
    code = ('import sys\n'
            'from hvsa_control.scenario import load_scenario\n'
            'for name in ("antagonistic_ii", "antagonistic_pd"):\n'
            '    load_scenario(name).build_controller()\n'
            'import hvsa_control.controller_node, hvsa_control.cmd_cli, hvsa_control.cmd_plan\n'
            'print(sorted(m for m in sys.modules if m.split(".")[0] == "hvsa_sim"))\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == '[]'
