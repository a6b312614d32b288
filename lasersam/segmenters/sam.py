"""SAM backends (``sam_vit_b``, ``sam_vit_l``, ``sam_vit_h``): segment_anything's predictor.

torch and segment_anything are imported only when a SAM segmenter is built, so
``import lasersam`` stays light; any exception at that import (not only ImportError: a
mismatched torchvision raises RuntimeError) becomes one :class:`SegmenterUnavailable` line
with the fix. Checkpoint path, first found: the ``checkpoint`` argument
(from ``LaserSAMConfig.checkpoint`` or a CLI flag passed into it), then the environment
variable ``LASERSAM_SAM_CHECKPOINT``; a model may register its own lookup in
``CHECKPOINT_RESOLVERS`` (MobileSAM: the file shipped in an installed package). Device: the
``device`` argument, else CUDA when available, else CPU.

Every model, real or the tiny test architecture (``sam_tiny``), is built without weights by its
builder and then loaded by the same :func:`load_sam` (``torch.load(weights_only=True)`` +
strict ``load_state_dict``), so a file that is not a SAM state dict fails with a clear error.

Prediction: all prompts of a view go through one batched ``SamPredictor.predict_torch`` call,
one positive point per prompt, ``multimask_output=True``; of SAM's three candidate masks per
prompt we keep the one with the highest predicted IoU (SAM's own recommendation for ambiguous
single-point prompts).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.segmenters.base import Segmenter, SegmenterUnavailable, register_segmenter

CHECKPOINT_ENV = "LASERSAM_SAM_CHECKPOINT"
CHECKPOINT_FILES = {
    "sam_vit_b": "sam_vit_b_01ec64.pth",
    "sam_vit_l": "sam_vit_l_0b3195.pth",
    "sam_vit_h": "sam_vit_h_4b8939.pth",
}
_DOWNLOAD = "https://dl.fbaipublicfiles.com/segment_anything/"
INSTALL_HINT = (
    "install the SAM extra: pip install 'lasersam-testbed[sam]' "
    "(torch, torchvision, segment-anything)"
)


def import_torch_sam() -> tuple[Any, Any]:
    """``(torch, segment_anything)``, or :class:`SegmenterUnavailable` with the fix.

    Any exception at import counts, not only ImportError: a torch/torchvision pair that does
    not match raises e.g. ``RuntimeError: operator torchvision::nms does not exist``.
    """
    try:
        import segment_anything
        import torch
    except Exception as exc:  # noqa: BLE001 - a broken install raises anything at import
        first = (str(exc).strip().splitlines() or [""])[0]
        raise SegmenterUnavailable(
            f"segmenter unavailable: torch + segment_anything do not import "
            f"({type(exc).__name__}: {first}); fix: {INSTALL_HINT}, with matching torch and "
            f"torchvision versions (pip install --force-reinstall torch torchvision)"
        ) from None
    return torch, segment_anything


def _import_sam() -> Any:
    return import_torch_sam()[1]


def build_tiny_sam(img_size: int = 64) -> Any:
    """A tiny randomly initialisable SAM from segment_anything's own modules (tests only).

    ViT encoder of depth 1, embed dim 16, patch 16, on ``img_size`` x ``img_size`` inputs;
    prompt embedding dim 32; the standard 3-output mask decoder with a 1-layer two-way
    transformer.
    """
    _import_sam()
    from segment_anything.modeling import (
        ImageEncoderViT,
        MaskDecoder,
        PromptEncoder,
        Sam,
        TwoWayTransformer,
    )

    dim, patch = 32, 16
    grid = img_size // patch
    return Sam(
        image_encoder=ImageEncoderViT(
            img_size=img_size, patch_size=patch, embed_dim=16, depth=1, num_heads=1,
            mlp_ratio=2.0, out_chans=dim, window_size=0, global_attn_indexes=(),
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=dim, image_embedding_size=(grid, grid),
            input_image_size=(img_size, img_size), mask_in_chans=4,
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=1, embedding_dim=dim, mlp_dim=64, num_heads=2),
            transformer_dim=dim, iou_head_depth=1, iou_head_hidden_dim=16,
        ),
    )


def _registry_builder(name: str) -> Callable[[], Any]:
    def build() -> Any:
        sa = _import_sam()
        return sa.sam_model_registry[name.removeprefix("sam_")](checkpoint=None)

    return build


MODEL_BUILDERS: dict[str, Callable[[], Any]] = {
    "sam_vit_b": _registry_builder("sam_vit_b"),
    "sam_vit_l": _registry_builder("sam_vit_l"),
    "sam_vit_h": _registry_builder("sam_vit_h"),
    "sam_tiny": build_tiny_sam,
}


def resolve_checkpoint(model: str, checkpoint: str | os.PathLike[str] | None) -> Path:
    """The checkpoint file to load: argument, else ``$LASERSAM_SAM_CHECKPOINT``; must exist."""
    path = checkpoint if checkpoint is not None else os.environ.get(CHECKPOINT_ENV)
    fname = CHECKPOINT_FILES.get(model, f"{model}.pth")
    where = (
        f"download {fname} from {_DOWNLOAD}{fname}" if model in CHECKPOINT_FILES
        else "save one with torch.save(model.state_dict(), path)"
    )
    if not path:
        raise SegmenterUnavailable(
            f"segmenter {model!r} needs a checkpoint: set [perception] checkpoint, pass "
            f"--checkpoint, or export {CHECKPOINT_ENV}=/path/{fname} ({where})"
        )
    p = Path(path).expanduser()
    if not p.is_file():
        raise SegmenterUnavailable(f"SAM checkpoint {str(p)!r} does not exist ({where})")
    return p


# model name -> its own checkpoint lookup (e.g. MobileSAM's shipped file); default below
CHECKPOINT_RESOLVERS: dict[str, Callable[[str | os.PathLike[str] | None], Path]] = {}


def load_sam(build_fn: Callable[[], Any], path: Path, device: str) -> Any:
    """Build a model with ``build_fn()`` and load the state dict at ``path`` onto ``device``."""
    torch, _ = import_torch_sam()
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise SegmenterUnavailable(
            f"{str(path)!r} is not a SAM checkpoint (torch.load failed: {type(exc).__name__})"
        ) from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise SegmenterUnavailable(f"{str(path)!r} is not a SAM checkpoint (no tensor state dict)")
    model = build_fn()
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[:2]
        raise SegmenterUnavailable(
            f"{str(path)!r} is not a checkpoint of this SAM architecture: {' '.join(first)}"
        ) from exc
    return model.to(device).eval()


def auto_device(device: str | None = None) -> str:
    """``device`` if given, else ``"cuda"`` when torch sees a GPU, else ``"cpu"``."""
    if device:
        return device
    torch, _ = import_torch_sam()

    return "cuda" if torch.cuda.is_available() else "cpu"


class SamSegmenter(Segmenter):
    """segment_anything's ``SamPredictor`` behind the :class:`Segmenter` interface."""

    def __init__(
        self,
        model: str = "sam_vit_b",
        checkpoint: str | os.PathLike[str] | None = None,
        device: str | None = None,
        build_fn: Callable[[], Any] | None = None,
    ) -> None:
        """Load the model.

        Args:
            model: registry name (``sam_vit_b``, ``sam_vit_l``, ``sam_vit_h``, ``sam_tiny``).
            checkpoint: state-dict file; default ``$LASERSAM_SAM_CHECKPOINT``.
            device: torch device string; default CUDA when available, else CPU.
            build_fn: builds the architecture (default: ``MODEL_BUILDERS[model]``).
        """
        sa = _import_sam()
        if build_fn is None:
            if model not in MODEL_BUILDERS:
                raise SegmenterUnavailable(
                    f"unknown SAM model {model!r}; known: {', '.join(sorted(MODEL_BUILDERS))}"
                )
            build_fn = MODEL_BUILDERS[model]
        self.name = model
        self.device = auto_device(device)
        resolver = CHECKPOINT_RESOLVERS.get(model)
        path = resolver(checkpoint) if resolver else resolve_checkpoint(model, checkpoint)
        self.model = load_sam(build_fn, path, self.device)
        self.predictor = sa.SamPredictor(self.model)
        self._shape: tuple[int, int] | None = None

    def set_image(self, image: NDArray[np.uint8]) -> None:
        """Embed an (H, W, 3) uint8 RGB image (SAM's ``set_image``, RGB format)."""
        img = self.check_image(image)
        self.predictor.set_image(np.ascontiguousarray(img), image_format="RGB")
        self._shape = img.shape[:2]

    def predict(self, points: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(k, H, W) bool masks for (k, 2) (x, y) prompts, one batched decoder call.

        Prompts are passed as SAM point coordinates in original-image pixels (x = column
        first, as SAM expects), scaled by the predictor's ``ResizeLongestSide`` to the model
        input size; each is one foreground point (label 1).
        """
        import torch

        if self._shape is None:
            raise SegmenterUnavailable("predict() called before set_image()")
        p = self.check_points(points, self._shape)
        H, W = self._shape
        if len(p) == 0:
            return np.zeros((0, H, W), bool)
        coords = self.predictor.transform.apply_coords(p.astype(np.float64), (H, W))
        pts = torch.as_tensor(coords, dtype=torch.float32, device=self.predictor.device)[:, None]
        labels = torch.ones((len(p), 1), dtype=torch.int64, device=self.predictor.device)
        with torch.inference_mode():
            masks, iou, _ = self.predictor.predict_torch(pts, labels, multimask_output=True)
        best = iou.argmax(dim=1)
        chosen = masks[torch.arange(len(p), device=masks.device), best]
        return chosen.cpu().numpy().astype(bool)


def _sam_builder(model: str) -> Callable[..., Segmenter]:
    def build(**options: Any) -> Segmenter:
        return SamSegmenter(model=model, **options)

    return build


for _name in MODEL_BUILDERS:
    register_segmenter(_name)(_sam_builder(_name))
