"""`import inference_toolkit`: the original's module name for the inference helper, for
inference scripts written for the original (`evaluation_toolkit.inference_toolkit`)."""

from evaluation_toolkit.inference_toolkit import Timer, inferenceFramework, inferenceSample

__all__ = ["Timer", "inferenceFramework", "inferenceSample"]
