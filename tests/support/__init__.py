"""Helpers shared by the test files: importable modules, not tests (``pythonpath = ["tests"]``).

Each module says whose helpers it holds; a test file imports them as ``from support.x import ...``
and never imports another test file (tests/test_structure.py checks it)."""
