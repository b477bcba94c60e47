"""Reproducing Section V: figure files, parallel cached point runs, CSV + PNG outputs."""
