"""Worked examples beyond the paper's pair."""
