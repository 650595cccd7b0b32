"""Offline data: collection, Minari datasets, and the HER relabelling sampler."""
