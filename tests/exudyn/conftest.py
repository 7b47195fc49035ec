"""Shared fixtures of the Exudyn tests."""
