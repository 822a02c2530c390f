"""``hvsa_analyze``: a side-by-side metrics table and overlaid figures from rosbag2 bags.

A bag that lacks messages (the recorder missed some, or it was killed and a segment is lost)
is still analysed, with a warning per problem on stderr; ``--complete`` refuses it (exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Sequence
import warnings

from hvsa_control.analysis import compute_metrics, markdown_table, text_table, Windows
from hvsa_control.analysis import windows_from_bag
from hvsa_control.bagio import IncompleteBagWarning, read_bag
from hvsa_control.errors import HvsaError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='hvsa_analyze', description=__doc__.split('\n')[0])
    parser.add_argument('bags', nargs='+', help='bag directories (offline or recorded)')
    parser.add_argument('--figure', help='write the overlaid figure to this PNG')
    parser.add_argument('--markdown', help='write the table as markdown to this file')
    parser.add_argument('--tracking-window', nargs=2, type=float, metavar=('START', 'END'),
                        help='s; default: the scenario stored in the bag, else 2 4')
    parser.add_argument('--settle-window', type=float, help='s; default 0.5')
    parser.add_argument('--force-time', type=float, help='s; default 1.9')
    parser.add_argument('--complete', action='store_true',
                        help='refuse a bag that lacks messages (exit 2) instead of warning')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', IncompleteBagWarning)  # reported below
            bags = [read_bag(Path(p), complete=args.complete) for p in args.bags]
        for bag in bags:
            for problem in bag.health.problems:
                print(f'hvsa_analyze: warning: {bag.path}: {problem}', file=sys.stderr)
        base = windows_from_bag(bags[0])
        windows = Windows(
            tuple(args.tracking_window) if args.tracking_window else base.tracking,
            args.settle_window if args.settle_window is not None else base.settle,
            args.force_time if args.force_time is not None else base.force_sample_time)
        metrics = [compute_metrics(b, windows) for b in bags]
    except HvsaError as exc:
        print(f'hvsa_analyze: error: {exc}', file=sys.stderr)
        return 2
    print(text_table(metrics, windows))
    if args.markdown:
        Path(args.markdown).write_text(markdown_table(metrics, windows) + '\n')
        print(f'markdown table written to {args.markdown}', file=sys.stderr)
    if args.figure:
        from hvsa_control.plotting import plot_runs
        plot_runs(bags, args.figure)
        print(f'figure written to {args.figure}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
