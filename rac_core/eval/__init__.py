"""Evaluation: prediction metrics (world-pixel PSNR / SSIM) and the prediction table."""

from rac_core.eval.metrics import METRICS, prediction_metrics, psnr, ssim, ssim_map, zeroed_psnr, zeroed_ssim
from rac_core.eval.prediction import PredictionResults, Score, SequencePredictor, evaluate_prediction

__all__ = [
    "METRICS",
    "PredictionResults",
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
