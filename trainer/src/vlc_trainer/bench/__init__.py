"""`vlc-bench`: benchmarks (not timed tests): ratios against a baseline in the same run, medians over repeats."""
