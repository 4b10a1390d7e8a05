"""Registers tests/analysis/_truth.py (the independent truth generators) as the module
``_ehd_tests_truth``, so test modules can import it under pytest's importlib import mode."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_NAME = "_ehd_tests_truth"
if _NAME not in sys.modules:
    _spec = importlib.util.spec_from_file_location(_NAME, Path(__file__).with_name("_truth.py"))
    _module = importlib.util.module_from_spec(_spec)
    sys.modules[_NAME] = _module  # before executing: its dataclasses look it up
    _spec.loader.exec_module(_module)
