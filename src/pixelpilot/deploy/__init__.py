"""Into the field: a trained run's greedy Q-network as ONNX (``onnx.py``) and a minimal camera loop
that drives it with onnxruntime (``serve.py``), no torch or pixelpilot training code needed there."""
