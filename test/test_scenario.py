"""Scenario files: every shipped one validates; bad input is refused by name, before running."""

from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from hvsa_control.errors import ConfigError
from hvsa_sim.scenario import load_scenario, shipped_scenarios

REPO = Path(__file__).resolve().parent.parent
STUDY = ['antagonistic_ii', 'antagonistic_pd', 'antagonistic_ii_perturbed',
         'antagonistic_pd_perturbed', 'antagonistic_ii_robust_perturbed']


def test_the_study_scenarios_are_shipped_and_valid():
    shipped = shipped_scenarios()
    for name in STUDY:
        assert name in shipped
        scenario = load_scenario(name)
        assert scenario.dt == 1e-4 and scenario.control_period == 1e-4
        assert scenario.duration == 6.0


def test_perturbed_scenarios_give_the_controller_the_papers_errors():
    scenario = load_scenario('antagonistic_ii_perturbed')
    model, truth = scenario.controller_model(), scenario.plant.model()
    assert model.motor_inertia == pytest.approx(0.7 * truth.motor_inertia)
    assert model.motor_friction == pytest.approx(1.3 * truth.motor_friction)
    assert scenario.plant.model().motor_inertia == pytest.approx([0.5, 0.5])


BAD = [
    ({'plant.mass': 1.0}, 'plant.mass', 'unknown key'),
    ({'plant.motor_inertia': 'heavy'}, 'plant.motor_inertia', 'expected a list'),
    ({'plant.motor_inertia': [0.5, 0.0]}, 'plant.motor_inertia', '> 0'),
    ({'plant.link_inertia': [[-1.0]]}, 'plant.link_inertia', 'positive definite'),
    ({'plant.tendon_stiffness': [500.0, -1.0]}, 'plant.tendon_stiffness', '> 0'),
    ({'dt': 0.0}, 'dt', '> 0'),
    ({'dt': 'fast'}, 'dt', 'expected a number'),
    ({'control_period': 1.5e-4}, 'control_period', 'multiple of dt'),
    ({'record_period': 2.5e-4}, 'record_period', 'multiple of control_period'),
    ({'controller.law': 'lqr'}, 'law', 'registered'),
    ({'controller.gains': {'kq': 1.0}}, 'gains.kq', 'unknown gain'),
    ({'timeline': [{'at': 0.0, 'pretension': {'value': [-1.0]}}]}, 'pretension.value', 'push'),
    ({'timeline': [{'at': 1.0, 'trajectory': {'goal': [0.2, 0.1], 'duration': 1.0}}]},
     'timeline[0].trajectory', 'needs 1'),
    ({'timeline': [{'at': 1.0}]}, 'timeline[0].at', 'exactly one'),
    # No pretension but a fast move: the reference needs a pushing tendon.
    ({'timeline': [{'at': 1.0, 'trajectory': {'goal': [0.2], 'duration': 0.5}}]}, 'timeline',
     'would push'),
]


@pytest.mark.parametrize('overrides,key,text', BAD, ids=[b[1] for b in BAD])
def test_bad_scenarios_are_refused_by_name(overrides, key, text):
    with pytest.raises(ConfigError) as info:
        load_scenario('antagonistic_ii', overrides)
    assert key in info.value.key
    assert text in str(info.value)


def test_cli_refuses_a_bad_file_with_exit_2_and_writes_nothing(tmp_path):
    data = yaml.safe_load((REPO / 'config' / 'scenarios' / 'antagonistic_ii.yaml').read_text())
    data['plant']['motor_inertia'] = [0.5, -0.5]
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data))
    bag = tmp_path / 'bag'
    proc = subprocess.run([sys.executable, '-m', 'hvsa_sim.scenario_cli', 'run', str(path),
                           '--bag', str(bag)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    assert 'plant.motor_inertia' in proc.stderr
    assert not bag.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bad.yaml']


def test_cli_list_names_the_study():
    proc = subprocess.run([sys.executable, '-m', 'hvsa_sim.scenario_cli', 'list'],
                          capture_output=True, text=True, cwd=REPO, check=True)
    for name in STUDY:
        assert name in proc.stdout
