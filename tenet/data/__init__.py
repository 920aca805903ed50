"""Expert demonstrations: naming.py (dataset ids), collect.py (rollouts, DART, workers) and
store.py (shards, the local Minari dataset, reading it back)."""
