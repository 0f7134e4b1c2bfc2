"""frtools.models: the networks and their loading.

- predictor.py: the FutureRay predictor (`FutureRayPredictor`, `PredictorConfig`);
- perception.py: the depth-to-range perception net;
- checkpoint.py: checkpoint writing and reading, ONNX opening, and `load_predictor` (the
  inference wrapper `LoadedPredictor` the planner's futureray forecaster runs).
Import the submodules directly: this package imports nothing itself, so that torch loads only
where a model is used.
"""
