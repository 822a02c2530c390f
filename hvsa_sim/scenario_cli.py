"""``hvsa_scenario``: list, check and run scenario files offline, writing a rosbag2 bag.

Exit codes: 0 done, 1 the run stopped on a fault (the bag up to the fault is written),
2 refused input (nothing is written).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Sequence

import yaml

from hvsa_control.analysis import compute_metrics, text_table
from hvsa_control.bagio import read_bag, STORAGES
from hvsa_control.errors import HvsaError
from hvsa_sim.runner import simulate, write_bag
from hvsa_sim.scenario import load_scenario, shipped_scenarios


def _parse_overrides(items: Sequence[str]) -> dict[str, object]:
    overrides: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition('=')
        if not sep or not key:
            raise HvsaError(f'--set expects KEY=VALUE (e.g. duration=1.0), got {item!r}')
        overrides[key] = yaml.safe_load(value)
    return overrides


def _progress(fraction: float) -> None:
    print(f'\r  simulating {fraction * 100:5.1f} %', end='', file=sys.stderr, flush=True)
    if fraction >= 1.0:
        print(file=sys.stderr)


def cmd_list(_: argparse.Namespace) -> int:
    for name, path in shipped_scenarios().items():
        description = (yaml.safe_load(path.read_text()) or {}).get('description', '')
        print(f'{name:36s} {description}')
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, _parse_overrides(args.set))
    print(f'{scenario.name}: valid ({scenario.controller.law}, {scenario.duration} s, '
          f'dt {scenario.dt} s, control period {scenario.control_period} s)')
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    bag_path = Path(args.bag)
    if bag_path.exists():
        raise HvsaError(f'--bag {bag_path} exists already; give a new directory')
    if not bag_path.parent.is_dir():
        raise HvsaError(f'--bag: parent folder {bag_path.parent} does not exist')
    scenario = load_scenario(args.scenario, _parse_overrides(args.set))
    print(f'running {scenario.name} ({scenario.controller.law}, {scenario.duration} s)',
          file=sys.stderr)
    log = simulate(scenario, None if args.quiet else _progress)
    write_bag(log, bag_path, args.storage)
    print(f'bag written to {bag_path}', file=sys.stderr)
    print(text_table([compute_metrics(read_bag(bag_path))]))
    if log.fault:
        print(f'FAULT: {log.fault}', file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='hvsa_scenario', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('list', help='name the shipped scenarios').set_defaults(func=cmd_list)
    for name, func, text in (('check', cmd_check, 'validate a scenario without running it'),
                             ('run', cmd_run, 'run a scenario and write its bag')):
        p = sub.add_parser(name, help=text)
        p.add_argument('scenario', help='shipped scenario name or path to a .yaml file')
        p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                       help='override a value, dotted keys (e.g. controller.gains.kp=400)')
        p.set_defaults(func=func)
        if name == 'run':
            p.add_argument('--bag', required=True, help='bag directory to create')
            p.add_argument('--storage', choices=sorted(STORAGES), default='mcap')
            p.add_argument('--quiet', action='store_true', help='no progress display')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except HvsaError as exc:
        print(f'hvsa_scenario: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
