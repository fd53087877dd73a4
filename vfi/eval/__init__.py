"""Experiments: the only package that imports both ``tasks/`` (truth, scoring) and ``policies/``."""
