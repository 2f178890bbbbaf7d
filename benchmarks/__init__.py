"""taifric benchmark suite (issue 5): python -m benchmarks [--quick] [--out renders/bench]."""
