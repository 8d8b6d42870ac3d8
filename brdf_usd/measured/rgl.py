"""RGL tensor-file ``.bsdf`` measurements (Dupuy & Jakob 2018). Placeholder until implemented."""

from __future__ import annotations

from .base import MeasuredBrdf


class RglBrdf(MeasuredBrdf):
    format = "rgl"
    extensions = (".bsdf",)

    @classmethod
    def sniff(cls, head: bytes) -> bool:
        return head.startswith(b"tensor_file\0")
