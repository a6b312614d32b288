"""Figures and pictures of runs; never imported by algorithm modules."""
