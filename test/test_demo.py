"""The main job end to end: hvsa_demo runs the graph, records, compares with offline."""

from pathlib import Path
import subprocess
import sys

from ros_helpers import claim_domain_id, ros_env

REPO = Path(__file__).resolve().parent.parent


def test_demo_runs_the_graph_and_matches_the_offline_run(tmp_path):
    out = tmp_path / 'demo'
    with claim_domain_id() as domain:
        proc = subprocess.run(
            [sys.executable, '-m', 'hvsa_sim.demo', '--out', str(out), '--laws',
             'antagonistic_ii', '--control-period', '0.001', '--no-003'],
            env=ros_env(domain, log_dir=tmp_path / 'ros_logs'), cwd=REPO,
            capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = (out / 'report.md').read_text()
    assert 'PASS: antagonistic_ii: the lockstep ROS run equals the offline run' in report
    assert 'PASS: antagonistic_ii: the recorder lost nothing' in report
    assert (out / 'bags' / 'antagonistic_ii' / 'metadata.yaml').is_file()
    assert (out / 'offline' / 'antagonistic_ii' / 'metadata.yaml').is_file()
    assert (out / 'demo.png').stat().st_size > 10_000
    assert str(out.resolve()) in proc.stdout


def test_demo_refuses_an_existing_output_folder(tmp_path):
    (tmp_path / 'taken').mkdir()
    proc = subprocess.run([sys.executable, '-m', 'hvsa_sim.demo', '--out',
                           str(tmp_path / 'taken')],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'exists already' in proc.stderr
    assert list((tmp_path / 'taken').iterdir()) == []
