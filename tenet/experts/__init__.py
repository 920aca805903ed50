"""Expert policies that produce demonstrations (Meta-World scripted policies)."""

from tenet.experts.metaworld import MetaWorldExpert

__all__ = ["MetaWorldExpert"]
