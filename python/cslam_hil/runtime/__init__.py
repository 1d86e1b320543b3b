"""The runtime: sources -> reorder buffer -> estimator -> outputs, on one clock."""
