"""Shared pytest fixtures for hvsa tests."""

from __future__ import annotations

from pathlib import Path
import sys

# ros_helpers lives beside this file; make it importable under any pytest import mode.
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_helpers import ros_context  # noqa: E402, F401  (registers the fixture)
