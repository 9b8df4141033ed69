"""The exported compensator step: its description (``step``), the C99 backend (``c99``), the ONNX backend
(``onnx_graph``). Depends on physics and learning only."""
from .c99 import c_header, c_source
from .onnx_graph import ONNX_IR_VERSION, ONNX_OPSET, onnx_model
from .step import BLENDS, NETWORK, SLOT_NAMES, STEPS, StepSpec, comment_text, single_arrays

__all__ = ["BLENDS", "NETWORK", "SLOT_NAMES", "STEPS", "StepSpec", "comment_text", "single_arrays", "c_header",
           "c_source", "onnx_model", "ONNX_OPSET", "ONNX_IR_VERSION"]
