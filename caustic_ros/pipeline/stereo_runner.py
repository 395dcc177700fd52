"""Stereo stages in stamp order: pair each rig's frames by stamp, run the stages one after another.

A single camera (a BlueROV2-class vehicle's) is a rig of its own: its frames go through the
stages that need no partner (features) as they come.

The live node and the replay hand every camera frame (with what the frame stages made of
it, e.g. its caustic mask) to :meth:`StereoRunner.offer`; once a frame's partner of the
same rig is there (:class:`~caustic_ros.pipeline.synchronizer.ApproximateTimeSynchronizer`),
the pair goes through the stereo stages in order (features, then odometry), each stage
reading the results of those before it. Stages keep state between pairs, so the runner is
driven from one thread, in the frames' order.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Protocol

from caustic_ros.errors import CausticError, ConfigError
from caustic_ros.pipeline.stage import Frame, Output, StageResult, StereoFrame
from caustic_ros.pipeline.synchronizer import ApproximateTimeSynchronizer


class StereoStage(Protocol):
    """A stage that takes a rig's synchronised pairs in stamp order."""

    name: ClassVar[str]

    def outputs(self) -> dict[str, str]:
        """The topics (last parts, under the rig's namespace) it publishes, and their kinds."""
        ...

    def process(self, pair: StereoFrame, upstream: Mapping[str, StageResult]) -> StageResult:
        """``upstream``: the results of the stereo stages before it on this pair, by name."""
        ...


@dataclasses.dataclass(frozen=True)
class CameraPair:
    """A stereo rig's two camera namespaces and the namespace its outputs go to, or a single camera.

    ``namespace`` is the cameras' common parent: ``/stereo`` for ``/stereo/left`` and
    ``/stereo/right``, where ``/stereo/features`` and ``/stereo/odometry`` are published. A
    single camera (:meth:`mono`) has no ``right`` and publishes under its own namespace
    (``/rov/front/features``), as VINS-Mono's and OpenVINS's monocular front ends expect.
    """

    left: str
    right: str
    namespace: str

    @classmethod
    def mono(cls, camera: str) -> CameraPair:
        """A single camera: its frames go through the stages alone, outputs under ``camera``."""
        return cls(left=camera, right="", namespace=camera)

    @property
    def is_mono(self) -> bool:
        """True for a single camera (no right partner)."""
        return not self.right

    @property
    def cameras(self) -> tuple[str, ...]:
        """The rig's camera namespaces: left and right, or the single camera."""
        return (self.left,) if self.is_mono else (self.left, self.right)

    @classmethod
    def of(cls, left: str, right: str) -> CameraPair:
        """The rig of two camera namespaces; its namespace is their common parent.

        Raises:
            ConfigError: the same camera twice.
        """
        if left == right:
            msg = f"a stereo rig needs two cameras, got {left} twice"
            raise ConfigError(msg)
        parts_left, parts_right = left.strip("/").split("/"), right.strip("/").split("/")
        common = []
        for a, b in zip(parts_left[:-1], parts_right[:-1]):
            if a != b:
                break
            common.append(a)
        return cls(left=left, right=right, namespace="/" + "/".join(common) if common else "")


def stereo_rigs(cameras: Sequence[str]) -> tuple[CameraPair, ...]:
    """The rigs among camera namespaces: every ``<rig>/left`` that has a ``<rig>/right``."""
    names = set(cameras)
    return tuple(CameraPair.of(camera, camera.removesuffix("/left") + "/right") for camera in sorted(names)
                 if camera.endswith("/left") and camera.removesuffix("/left") + "/right" in names)


def camera_rigs(cameras: Sequence[str]) -> tuple[CameraPair, ...]:
    """Every camera in a rig: the stereo rigs of :func:`stereo_rigs`, then each camera that is
    in none of them as a single camera (:meth:`CameraPair.mono`), in name order."""
    stereo = stereo_rigs(cameras)
    paired = {camera for rig in stereo for camera in rig.cameras}
    return stereo + tuple(CameraPair.mono(camera) for camera in sorted(set(cameras)) if camera not in paired)


@dataclasses.dataclass
class StereoCounts:
    """Per rig: pairs processed, frames that found no partner, pairs a stage refused and why."""

    pairs: collections.Counter[str] = dataclasses.field(default_factory=collections.Counter)
    failed: collections.Counter[str] = dataclasses.field(default_factory=collections.Counter)
    last_error: dict[str, str] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class StereoOutcome:
    """One processed pair: the pair, every stage's result and the outputs to publish, in order."""

    rig: CameraPair
    pair: StereoFrame
    results: Mapping[str, StageResult]
    outputs: tuple[Output, ...]


class StereoRunner:
    """Synchronise each rig's frames and run the stereo stages on every pair.

    Args:
        rigs: the stereo rigs.
        stage_factory: ``stage_factory(rig)`` -> the rig's stereo stages, in order; each
            rig gets instances of its own, since stages keep state.
        queue_size, slop_s: the synchronizer's (message_filters' meaning).
    """

    def __init__(self, rigs: Sequence[CameraPair], stage_factory: Any, *, queue_size: int = 10,
                 slop_s: float = 0.01) -> None:
        self.rigs = tuple(rigs)
        self._stages: dict[CameraPair, list[StereoStage]] = {rig: list(stage_factory(rig)) for rig in self.rigs}
        self._syncs = {rig: ApproximateTimeSynchronizer((rig.left, rig.right), queue_size=queue_size, slop_s=slop_s)
                       for rig in self.rigs if not rig.is_mono}
        self._rig_of = {camera: rig for rig in self.rigs for camera in rig.cameras}
        self.counts = StereoCounts()

    def stages(self, rig: CameraPair) -> list[StereoStage]:
        return self._stages[rig]

    def outputs(self) -> dict[tuple[CameraPair, str], str]:
        """Every ``(rig, topic name)`` the stages publish, with its kind."""
        return {(rig, name): kind for rig, stages in self._stages.items() for stage in stages
                for name, kind in stage.outputs().items()}

    def offer(self, frame: Frame, frame_results: Mapping[str, Any]) -> StereoOutcome | None:
        """Hand over one camera frame and its frame stages' values; returns the pair it completed, processed.

        A stage that raises a :class:`CausticError` on a pair (a mask of another size, a
        missing calibration) ends that pair: it is counted with its reason, the stages'
        state stays, and nothing of it is published.
        """
        rig = self._rig_of.get(frame.camera)
        if rig is None:
            return None
        if rig.is_mono:
            pair = StereoFrame(left=frame, right=None, left_results=dict(frame_results))
        else:
            matched = self._syncs[rig].add(frame.camera, frame.stamp_ns, (frame, dict(frame_results)))
            if matched is None:
                return None
            (left, left_results), (right, right_results) = matched.items
            pair = StereoFrame(left=left, right=right, left_results=left_results, right_results=right_results)
        results: dict[str, StageResult] = {}
        outputs: list[Output] = []
        for stage in self._stages[rig]:
            try:
                result = stage.process(pair, results)
            except CausticError as exc:
                self.counts.failed[rig.namespace] += 1
                self.counts.last_error[rig.namespace] = f"{stage.name}: {exc}"
                return None
            results[stage.name] = result
            outputs.extend(result.outputs)
        self.counts.pairs[rig.namespace] += 1
        return StereoOutcome(rig=rig, pair=pair, results=results, outputs=tuple(outputs))

    def flush(self) -> None:
        """The end of the input: frames still waiting for a partner are counted as unpaired."""
        for sync in self._syncs.values():
            sync.flush()

    def unpaired(self, rig: CameraPair) -> int:
        """Frames of ``rig`` that found no partner (so far); a single camera needs none."""
        if rig.is_mono:
            return 0
        return sum(self._syncs[rig].counts.unmatched.values())
