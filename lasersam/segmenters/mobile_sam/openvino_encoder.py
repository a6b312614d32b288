"""The TinyViT encoder compiled by OpenVINO (optional; the segmenter falls back to torch).

The torch module is exported once per input shape (``torch.export`` -> ``openvino.convert_model``,
~10 s), saved as OpenVINO IR in the user cache folder keyed by a hash of the encoder's weights,
the input shape and the OpenVINO version, and compiled for the CPU (~1.5 s per process).
``precision="bf16"`` lets OpenVINO run matrix work in bfloat16 (AMX / AVX-512 BF16 where the CPU
has them); ``"f32"`` matches torch to ~1e-6.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from lasersam.segmenters.mobile_sam.checkpoint import CACHE_ENV


def _cache_dir() -> Path:
    base = os.environ.get(CACHE_ENV) or os.environ.get("XDG_CACHE_HOME") or "~/.cache"
    return Path(base).expanduser() / "lasersam" / "openvino"


def weights_fingerprint(module: Any) -> str:
    """SHA-256 (first 16 hex digits) of a torch module's state dict: names, shapes, bytes."""
    h = hashlib.sha256()
    for name, t in module.state_dict().items():
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


class OpenVinoEncoder:
    """Callable ``(B, 3, H, W) float32 torch tensor -> (B, 256, H/16, W/16) torch tensor``."""

    def __init__(self, encoder: Any, precision: str = "bf16", threads: int | None = None) -> None:
        """Wrap a torch encoder; raises ImportError (or anything) if OpenVINO is unusable."""
        import openvino

        self._ov = openvino
        self._core = openvino.Core()
        self.encoder = encoder
        self.precision = precision
        self.threads = threads
        self._key = weights_fingerprint(encoder)
        self._compiled: dict[tuple[int, ...], Any] = {}

    def _ir_path(self, shape: tuple[int, ...]) -> Path:
        tag = "x".join(map(str, shape))
        return _cache_dir() / f"tinyvit_{self._key}_{tag}_ov{self._ov.__version__}.xml"

    def compiled(self, shape: tuple[int, ...]) -> Any:
        """The compiled model for one input shape (converted and cached on first use)."""
        if shape in self._compiled:
            return self._compiled[shape]
        import torch

        path = self._ir_path(shape)
        if not path.is_file():
            with torch.no_grad():
                ep = torch.export.export(self.encoder, (torch.zeros(shape),))
            model = self._ov.convert_model(ep)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.xml")
            self._ov.save_model(model, str(tmp), compress_to_fp16=False)
            os.replace(tmp.with_suffix(".bin"), path.with_suffix(".bin"))
            os.replace(tmp, path)
        config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": self.precision,
                                  "PERFORMANCE_HINT": "LATENCY"}
        if self.threads:
            config["INFERENCE_NUM_THREADS"] = int(self.threads)
        self._compiled[shape] = self._core.compile_model(str(path), "CPU", config)
        return self._compiled[shape]

    def __call__(self, x: Any) -> Any:
        """Encode a (B, 3, H, W) float32 CPU tensor."""
        import torch

        cm = self.compiled(tuple(x.shape))
        out = cm(np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32))[0]
        return torch.from_numpy(np.asarray(out))
