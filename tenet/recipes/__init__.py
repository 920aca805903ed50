"""Variants of training that call train.fit: policy-guided rounds, Ant-Dir's heading rotation,
and the studies around it (the text probe, figures)."""
