"""Linearized and nonlinear AUV diving model and the plant node."""
