"""Stress sweeps: a grid of sensor / navigation parameter values, one study per cell (`optigeo stress`)."""
