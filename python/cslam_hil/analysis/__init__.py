"""Post-analysis of cslam-hil logs: load MCAPs (truncated ones too), score tracks against
simulation truth or GNSS, draw the seed paper's figures, write metrics.json and report.html,
export TUM trajectories and g2o pose graphs; error metrics against ground truth or GPS
(``metrics``, used by ``cslam-hil eval``)."""

from cslam_hil.analysis.report import AnalysisResult, analyze, load_truth_file, truth_from_gps

__all__ = ["AnalysisResult", "analyze", "load_truth_file", "truth_from_gps"]
