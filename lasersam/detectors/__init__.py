"""Change detectors from inside and outside the project, through one contract.

- :mod:`~lasersam.detectors.api`: the :class:`ChangeDetector` protocol (LaserSAM's ``detect``
  call), the :class:`DetectorContext` a factory gets, teach :class:`Keyframes`;
- :mod:`~lasersam.detectors.registry`: method specs (``NAME``, ``package.module:factory``,
  options ``[key=value,...]``), the ``lasersam.detectors`` entry points, :func:`build_detector`;
- :mod:`~lasersam.detectors.contract`: every detector call checked (:class:`DetectorError`,
  :func:`call_detect`, :func:`check_detection`, the ``--detector-timeout-s`` timeout);
- :mod:`~lasersam.detectors.builtin`: ``lasersam``, ``pixel_baseline``, ``3d_baseline``.

The peer DUFOMap is :mod:`lasersam.peers.dufomap` (entry point ``dufomap``, ``peers`` extra).
"""

from lasersam.detectors.api import (
    ChangeDetector,
    DetectorContext,
    DetectorFactory,
    Keyframe,
    Keyframes,
    T_live_map,
    camera_view,
    warm_up,
)
from lasersam.detectors.contract import (
    DetectorError,
    build_checked,
    call_detect,
    check_detection,
    warm_up_checked,
)
from lasersam.detectors.registry import (
    BUILTIN_FACTORIES,
    ENTRY_POINT_GROUP,
    DetectorSpecError,
    MethodSpec,
    available,
    build_detector,
    method_key,
    parse_spec,
    resolve_factory,
)

__all__ = [
    "BUILTIN_FACTORIES",
    "ENTRY_POINT_GROUP",
    "ChangeDetector",
    "DetectorContext",
    "DetectorError",
    "DetectorFactory",
    "DetectorSpecError",
    "Keyframe",
    "Keyframes",
    "MethodSpec",
    "T_live_map",
    "available",
    "build_checked",
    "build_detector",
    "call_detect",
    "camera_view",
    "check_detection",
    "method_key",
    "parse_spec",
    "resolve_factory",
    "warm_up",
    "warm_up_checked",
]
