"""curio: curiosity-driven, off-policy, life-long robot learning in JAX."""

__version__ = "0.1.0"
