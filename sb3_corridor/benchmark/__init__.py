"""Speed benchmarks: scripts that print numbers and ratios (never timed test asserts)."""
