"""Agents (interfaces in ``base``) and their backends (``offline``, later OpenAI-compatible
and transformers)."""
