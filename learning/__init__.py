"""Residual learning: excitation data, residual targets, one GP per output, fast predictor."""
