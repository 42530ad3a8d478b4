"""Evaluation toolkit for depth datasets built by rdc (the rigid depth constructor).

- `InferenceFramework` (`evaluation_toolkit.inference`): run a depth method on the
  evaluation frames with earlier frames, intrinsics and poses, time it, save its
  estimates (`depth_inference` on the command line);
- `evaluate` (`evaluation_toolkit.evaluation`): metrics, plots and results tables
  (`depth_evaluation` on the command line);
- `evaluation_toolkit.metrics`: the metric definitions;
- `inferenceFramework` (`evaluation_toolkit.inference_toolkit`, also the module
  `inference_toolkit`): the original's names, for inference scripts written for it.
"""

from evaluation_toolkit.dataset import EvaluationError
from evaluation_toolkit.evaluation import EvaluationOptions, EvaluationResult, evaluate
from evaluation_toolkit.inference import InferenceFramework, InferenceSample, Timer
from evaluation_toolkit.inference_toolkit import inferenceFramework, inferenceSample
from evaluation_toolkit.metrics import AVERAGINGS, METRICS, MetricAccumulator, depth_metrics

__version__ = "0.1.0"
__all__ = [
    "AVERAGINGS",
    "METRICS",
    "EvaluationError",
    "EvaluationOptions",
    "EvaluationResult",
    "InferenceFramework",
    "InferenceSample",
    "MetricAccumulator",
    "Timer",
    "depth_metrics",
    "evaluate",
    "inferenceFramework",
    "inferenceSample",
]
