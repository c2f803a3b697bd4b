"""Deployment on the robot: ``runtime`` runs an ``adapt export`` folder (a model in the format of
one of the runtimes of ``runtimes/``, OpenVINO or ONNX, with its ``model.json``) with numpy and PIL
only, no PyTorch, and needs the optional ``[deploy]`` extra (checked by ``adapt.utils.extras``).
Writing the export is ``adapt.commands.export``, with the converter each runtime registers; the
``adapt export`` command is in ``adapt.cli``. Layer 2, beside ``adapt.models`` and
``adapt.losses``: may import the layers below (it uses ``adapt.data.decode``, ``adapt.utils`` and
``adapt.errors``), and imports no torch so that an export runs without it (a runtime's converter
imports it when ``adapt export`` calls it)."""
