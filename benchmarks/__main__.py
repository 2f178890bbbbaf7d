"""python -m benchmarks: the same as ``taifric bench`` (the suite lives in taifric.bench)."""
import sys

from taifric.bench_cli import main

sys.exit(main())
