"""Post-analysis: error metrics against ground truth or GPS (``metrics``)."""
