"""ONNX (``model.onnx``), written by torch.onnx and run by ONNX Runtime's CPU provider."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from adapt.deploy.runtimes.registry import INPUT, OUTPUT, Runtime, register
from adapt.utils.extras import require


@register("onnx")
class ONNX(Runtime):
    title = "ONNX Runtime"
    file = "model.onnx"
    # torch.onnx translates with onnxscript; the check runs the file with onnxruntime
    requires = ("onnx", "onnxscript", "onnxruntime")

    def __init__(self, file: Path, precision: str, threads: int | None):
        ort = require("onnxruntime", "an ONNX export", self.extra)
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(file), options, providers=["CPUExecutionProvider"])
        self.precision = "f32"  # the CPU provider computes in the graph's fp32

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {INPUT: batch})[0]

    @staticmethod
    def convert(program, size: tuple[int, int], folder: Path) -> dict:
        import torch

        onnx = require("onnx", "adapt export --format onnx", ONNX.extra)
        # its optimiser logs every pass at INFO, which the CLI shows
        for name in ("onnx_ir", "onnxscript"):
            logging.getLogger(name).setLevel(logging.WARNING)
        onnx_program = torch.onnx.export(program, dynamo=True, input_names=[INPUT], output_names=[OUTPUT], verbose=False)
        file = folder / ONNX.file
        onnx_program.save(str(file), external_data=False)
        opset = next(o.version for o in onnx.load(str(file), load_external_data=False).opset_import if o.domain in ("", "ai.onnx"))
        return {"onnx": onnx.__version__, "opset": opset}
