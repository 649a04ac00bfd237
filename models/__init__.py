"""Fitted models: designs of experiments, response surfaces with ANOVA, classifiers, shipped artifacts.

Imports `simulator` and `monitor.dsp` only (DESIGN.md import direction).
"""
