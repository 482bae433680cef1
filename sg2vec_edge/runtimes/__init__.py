"""Running exported files from Python: ONNX Runtime (``onnx_runtime``), TorchScript and
eager PyTorch (``torch_runtime``) behind one ``run(inputs) -> outputs``, the facts an
exported file carries about itself (``artifacts``), and a clip streamed through sg2vec
as a C++ consumer would (``clip_runner``)."""
