"""The paper's PointNet-style network (§2.2–2.4) and a generalizing variant.

Parts, each with one job: ``inputs`` (numpy: presses → 10×13 input, the 3.2 cm rule),
``canonical`` (numpy: the geometric pre-fit the ``refine`` recipe works relative to),
``recipes`` (what each recipe feeds the net and how its output is decoded), ``model`` (torch),
``dataset`` (collection sessions → samples), ``train``, ``export`` (torch → ONNX + model card),
``runtime`` (onnxruntime only: the ``network`` estimator). Only ``model``, ``train`` and
``export`` import torch. Importing this package registers ``network`` with the estimators.
"""
from hapticalign.models.estimators import register
from hapticalign.models.network.runtime import NetworkEstimator

register("network", NetworkEstimator)

__all__ = ["NetworkEstimator"]
