"""Evaluation: prediction metrics (world-pixel PSNR / SSIM), the prediction table, reports."""

from rac_core.eval.metrics import METRICS, prediction_metrics, psnr, ssim, ssim_map, zeroed_psnr, zeroed_ssim
from rac_core.eval.prediction import PredictionResults, Score, SequencePredictor, evaluate_prediction
from rac_core.eval.report import Report

__all__ = [
    "METRICS",
    "PredictionResults",
    "Report",
    "Score",
    "SequencePredictor",
    "evaluate_prediction",
    "prediction_metrics",
    "psnr",
    "ssim",
    "ssim_map",
    "zeroed_psnr",
    "zeroed_ssim",
]
