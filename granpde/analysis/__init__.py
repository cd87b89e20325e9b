"""Analysis of runs and of the linear theory: dispersion tables and datasets,
growth-rate verification, plug-train diagnostics, and the seed paper's printed theory."""
