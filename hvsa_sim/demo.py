"""``hvsa_demo``: the main job. For now it runs the paper-000 study offline (``hvsa_study``)."""

from __future__ import annotations

import sys
from typing import Sequence

from hvsa_sim import study


def main(argv: Sequence[str] | None = None) -> int:
    return study.main(argv)


if __name__ == '__main__':
    sys.exit(main())
