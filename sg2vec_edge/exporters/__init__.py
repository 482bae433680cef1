"""Exporters: ONNX (per target flavour) and TorchScript, with checks and a manifest."""
