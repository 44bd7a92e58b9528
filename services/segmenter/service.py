"""The segmenter as a service: an RGB image and the target's words in; instance labels out.

It runs on the GPU server (deploy/gpu_server.toml); perception's `remote` backend calls it.
Without its packages or weights the service still starts, says why in its health reply,
and answers every request with `ServiceUnavailable`, so that an episode ends with that
reason instead of a process that never came up.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol import keys as K
from protocol import messages as m
from protocol.errors import ConfigError, InvalidRequest, ServiceUnavailable
from services.common.service import Endpoint, Service
from services.segmenter.compose import Composed

MAX_DESCRIPTION_CHARS = 256


class SegmenterService(Service):
    """Answers `segment` with a model that turns (rgb, words) into `Composed` labels.

    Args:
        load: builds the model (e.g. `GroundedSam2(...)`); a `ConfigError` from it leaves
            the service up but unready, with the error as its reason.
        instance: service instance name.
    """

    name = K.SEGMENTER

    def __init__(self, load: Callable[[], object], instance: str = "0") -> None:
        super().__init__(instance)
        self._model: object | None = None
        self.unready = ""
        try:
            self._model = load()
        except ConfigError as exc:
            self.unready = str(exc)

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.SEGMENT, m.SegmentRequest, self.segment)]

    def health_detail(self) -> dict[str, str]:
        if self._model is None:
            return {"model": f"not ready: {self.unready}"}
        return {"model": str(getattr(self._model, "description", type(self._model).__name__))}

    def segment(self, request: m.SegmentRequest) -> m.SegmentReply:
        """Segment one image.

        Raises:
            InvalidRequest: an empty image or a description over `MAX_DESCRIPTION_CHARS`.
            ServiceUnavailable: the model did not load (its reason).
        """
        h, w = request.rgb.shape[:2]
        if h == 0 or w == 0:
            raise InvalidRequest(f"the image is {w}x{h} px", field="rgb")
        if len(request.target_description) > MAX_DESCRIPTION_CHARS:
            raise InvalidRequest(
                f"the description has {len(request.target_description)} characters, "
                f"at most {MAX_DESCRIPTION_CHARS}",
                field="target_description",
            )
        if self._model is None:
            raise ServiceUnavailable(f"the segmenter has no model: {self.unready}")
        found: Composed = self._model.segment(request.rgb, request.target_description)  # type: ignore[attr-defined]
        return m.SegmentReply(
            labels=found.labels,
            scores=found.scores,
            target_label=found.target_label,
            target_score=found.target_score,
            model=self.health_detail()["model"],
        )
