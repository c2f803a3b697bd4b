"""Deployment on the robot: ``runtime`` runs an ``adapt export`` folder (an OpenVINO or ONNX model
with its ``model.json``) with numpy and PIL only, no PyTorch, and needs the optional ``[deploy]``
extra (checked by ``adapt.utils.extras``). Writing the export is ``adapt.commands.export``; the
``adapt export`` command is in ``adapt.cli``. Layer 2, beside ``adapt.models`` and
``adapt.losses``: may import the layers below (it uses ``adapt.data.decode``, ``adapt.utils`` and
``adapt.errors``), and imports no torch so that an export runs without it."""
