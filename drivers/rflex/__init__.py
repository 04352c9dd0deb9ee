"""The rFLEX protocol of RWI bases (``../shared/specs/rflex.md``), sans-IO: framing (:mod:`.codec`),
typed messages (:mod:`.messages`) and per-model constants and sensor layouts (:mod:`.model`). Shared by
the host driver (``drivers.base``) and the simulator's firmware emulation (``drivers.sim``)."""

from drivers.rflex.codec import DecoderStats, Frame, FrameDecoder, Port, encode_frame
from drivers.rflex.model import B14R, B21R, IrLayout, ModelConstants, SonarBankTable

__all__ = [
    "B14R",
    "B21R",
    "DecoderStats",
    "Frame",
    "FrameDecoder",
    "IrLayout",
    "ModelConstants",
    "Port",
    "SonarBankTable",
    "encode_frame",
]
