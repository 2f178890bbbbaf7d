"""python -m taifric.bench [--quick] [--out renders/bench] [--only SECTION ...]"""
import sys

from taifric.bench_cli import main

sys.exit(main())
