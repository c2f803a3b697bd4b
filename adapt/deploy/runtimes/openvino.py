"""OpenVINO IR (``model.xml`` + ``model.bin``), run by OpenVINO's CPU plugin."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.deploy.runtimes.registry import INPUT, OUTPUT, Runtime, register
from adapt.utils.extras import require


@register("openvino")
class OpenVINO(Runtime):
    title = "OpenVINO"
    file = "model.xml"
    requires = ("openvino",)

    def __init__(self, file: Path, precision: str, threads: int | None):
        ov = require("openvino", "an OpenVINO export", self.extra)
        config = {}
        if precision == "f32":
            config["INFERENCE_PRECISION_HINT"] = "f32"
        if threads:
            config["INFERENCE_NUM_THREADS"] = threads
        core = ov.Core()
        self.compiled = core.compile_model(core.read_model(file), "CPU", config)
        self.precision = self.compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()  # "f32", "bf16"

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        return self.compiled(batch)[0]

    @staticmethod
    def convert(program, size: tuple[int, int], folder: Path) -> dict:
        ov = require("openvino", "adapt export --format openvino", OpenVINO.extra)
        graph = ov.convert_model(program)
        # the frontend leaves height and width open too; fixed, they let the CPU plugin plan for them
        graph.reshape({0: ov.PartialShape([-1, 3, *size])})
        graph.inputs[0].get_tensor().set_names({INPUT})
        graph.outputs[0].get_tensor().set_names({OUTPUT})
        # save_model halves the weights to fp16 unless told not to: the export stays fp32
        ov.save_model(graph, str(folder / OpenVINO.file), compress_to_fp16=False)
        return {"openvino": ov.__version__.split("-")[0]}
