"""The speed switches of the ``mobile_sam`` segmenter, and how the CPU-dependent ones default.

Each step of the fast path is a switch of :class:`MobileSamOptions`, so the benchmark can
measure it against the eager baseline:

- ``batch_views``: the live and the map view go through the encoder in one (2, ...) batch.
- ``crop_padding``: the encoder runs on the resized image padded only to a multiple of 64 px
  (a 128 x 256 view -> 512 x 1024, not 1024 x 1024; embedding 32 x 64), and the decoder on
  that smaller embedding with the matching slice of the positional encoding. Masks differ
  slightly at the image's bottom edge (zero padding instead of encoded padding).
- ``low_res_masks``: the decoder's low-resolution logits (input / 4: exactly 128 x 256 for a
  128 x 256 view) are cropped and resized once to the view size, instead of being upsampled
  to 1024 x 1024, cropped and resized back; only the best of the 3 candidate masks is kept.
- ``input_long_side``: the view is resized to this long side before encoding (SAM: 1024; 512
  quarters the encoder's work; a 128 x 256 view holds no detail that needs a 4x upsample).
- ``encoder``: ``"openvino"`` runs the encoder compiled by OpenVINO (optional package; see
  :mod:`.openvino_backend`; images one at a time), ``"torch"`` in torch, ``"auto"`` OpenVINO
  when it imports and the device is the CPU, else torch (also if its conversion fails).
- ``decoder``: the same choice for the mask decoder (prompts padded to a multiple of
  ``PROMPT_BUCKET`` by repeating the last one, so one compiled shape serves every frame;
  ``decoder_bfloat16``: OpenVINO's bf16 hint for it too).
- ``bfloat16``: the encoder's matrix work in bfloat16: torch CPU autocast, or OpenVINO's
  ``INFERENCE_PRECISION_HINT=bf16``. Default (None): on only where the hardware computes bf16
  (AMX or AVX-512 BF16 on a CPU, :func:`.cpu.has_bf16`; a bf16-capable GPU); on a CPU without
  it bf16 is emulated and several times slower than float32.
- ``int8``: the OpenVINO encoder quantized to INT8 by NNCF (post-training, calibrated on
  :func:`.calibration.calibration_views`, the quantized IR cached; the first use per input
  shape takes minutes). Default (None): on only where the CPU computes 8-bit dot products in
  hardware (VNNI or AMX INT8, :func:`.cpu.has_int8`) and the encoder runs in OpenVINO on the
  CPU; on the 2-core AVX2 machine (no VNNI) it passed the accuracy gate but was not faster
  than f32.
- ``channels_last``: the encoder in channels-last memory format.
- ``cache_size``: embeddings of map views given a ``map_key`` are kept (LRU), so a map view
  rendered from the same pose (e.g. a camera at the teach vertex) is encoded once.
- ``content_cache``: the embeddings of the last few images are kept by their bytes (a BLAKE2
  digest, ~0.1 ms per view), so the same image is encoded once: several detectors sharing
  one segmenter on one frame (the rows of ``lasersam eval``, its ablation) cost one encoding.

The bf16 and INT8 switches default to None: :func:`resolve_bf16` and :func:`resolve_int8` turn
them on only where the hardware computes them (:mod:`.cpu`: the CPU's flags, or a bf16-capable
GPU), so the choice follows the CPU a run is on and is the same for every run on it.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, replace
from typing import Any, Literal


@dataclass(frozen=True)
class MobileSamOptions:
    """Speed switches of :class:`~.segmenter.MobileSamSegmenter` (module docstring).

    Defaults are the measured best. ``threads``: torch intra-op threads (process-wide
    ``torch.set_num_threads``); None keeps torch's default (one per core).
    """

    batch_views: bool = True
    crop_padding: bool = True
    low_res_masks: bool = True
    input_long_side: int = 1024
    encoder: Literal["auto", "torch", "openvino"] = "auto"
    decoder: Literal["auto", "torch", "openvino"] = "auto"
    bfloat16: bool | None = None
    decoder_bfloat16: bool | None = None
    int8: bool | None = None
    channels_last: bool = False
    cache_size: int = 8
    content_cache: int = 4
    threads: int | None = None

    def with_(self, **changes: Any) -> MobileSamOptions:
        """A copy with some fields changed."""
        return replace(self, **changes)


def resolve_bf16(choice: bool | None, device: str, torch: Any = None) -> bool:
    """A bf16 switch resolved: as given, or (None) whether the hardware computes bf16.

    On the CPU: AMX or AVX-512 BF16 (:func:`.cpu.has_bf16`); on CUDA: torch's word.
    """
    if choice is not None:
        return bool(choice)
    if device == "cpu":
        from lasersam.segmenters.mobile_sam.cpu import has_bf16

        return has_bf16()
    return bool(torch is not None and str(device).startswith("cuda")
                and torch.cuda.is_bf16_supported())


def resolve_int8(choice: bool | None, device: str, encoder: str) -> bool:
    """The INT8 switch resolved: as given, or (None) whether the CPU has VNNI / AMX INT8.

    Only an OpenVINO encoder on the CPU quantizes (with NNCF installed), so None is off on a
    GPU, with ``encoder="torch"`` or without NNCF (:func:`.cpu.has_int8`).
    """
    if choice is not None:
        return bool(choice)
    if device != "cpu" or encoder == "torch":
        return False
    from lasersam.segmenters.mobile_sam.cpu import has_int8

    return has_int8() and importlib.util.find_spec("nncf") is not None
