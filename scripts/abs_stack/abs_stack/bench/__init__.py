"""Library of the benchmark scripts (scripts/bench_*.py): shared helpers and the sweep grid."""
