"""Library of the benchmark scripts (scripts/bench_*.py): their shared helpers and the sweep grid."""
