"""Shipped network models: ``<name>.onnx`` with its model card ``<name>.json`` (see docs/network.md)."""
