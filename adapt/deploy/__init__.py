"""Deployment: ``adapt export`` writes a run's or a route's model as an OpenVINO or ONNX model
with its preprocessing and a ``model.json``; ``adapt.deploy.runtime`` runs such an export with
numpy and PIL only. Both need the optional ``[deploy]`` extra (checked by ``adapt.utils.extras``)."""
