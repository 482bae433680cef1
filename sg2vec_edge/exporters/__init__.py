"""Exporters: the export job, weights to checked files and their manifest
(``pipeline``); ONNX in a target's flavour (``onnx_export``) and the graph passes every
ONNX file gets (``onnx_passes``); TorchScript for LibTorch (``torchscript_export``); the
exported files' outputs against a float64 run (``parity``); and whether a target's
runtime will parse a file (``check``)."""
