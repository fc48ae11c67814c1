"""``python -m pipeline.bench _one SPEC_JSON``: one measurement in this (fresh) process."""
import sys

from pipeline.bench import main

sys.exit(main())
