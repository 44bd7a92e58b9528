"""Messages of the VLM gateway: one model request in, one answer (or a typed error) out.

The gateway (`services/vlm_gateway`) is the only process that talks to a vision-language
model; policies send it a `VlmRequest` on ``torc/<ns>/vlm_gateway/generate``.
"""

from __future__ import annotations

from typing import Literal

from protocol.codec import message, struct

ImageType = Literal["image/png", "image/jpeg"]


@struct
class VlmImage:
    """An image for the model.

    Attributes:
        media_type: "image/png" or "image/jpeg".
        data: the encoded image bytes.
    """

    media_type: ImageType
    data: bytes


@message("torc.VlmRequest")
class VlmRequest:
    """One model call.

    Attributes:
        model: model id; "" uses the gateway's configured model.
        system: system instruction text.
        user: user text (the prompt), sent after the images.
        images: images, in order.
        response_schema: JSON schema (as JSON text) the answer must satisfy; "" for free text.
        temperature: sampling temperature, >= 0.
        deadline_s: seconds from receipt within which the gateway answers or fails, > 0.
        episode_id: the episode the call serves, for accounting ("" outside an episode).
        purpose: who asks and why, for logs and accounting (e.g. "vlm_select step 2").
    """

    model: str
    system: str
    user: str
    images: list[VlmImage]
    response_schema: str
    temperature: float
    deadline_s: float
    episode_id: str
    purpose: str


@message("torc.VlmReply")
class VlmReply:
    """The model's answer and what it cost.

    Attributes:
        text: the answer text as the model gave it.
        json: the answer parsed and validated against `response_schema`, re-serialised as
            canonical JSON text ("" when the request had no schema).
        backend: the backend that answered ("gemini", "openai", "replay").
        model: the model that answered.
        cached: True when this request made no provider call: the answer came from the
            cache, or from an identical request that was in flight at the same time.
        input_tokens: prompt tokens the provider counted (as recorded, for cached answers).
        output_tokens: answer tokens.
        latency_s: wall time of this request in the gateway [s].
        provider_latency_s: wall time of the provider call that produced the answer [s]
            (as recorded, for cached answers).
        cost_usd: estimated cost of this request [USD] (0 when `cached`).
    """

    text: str
    json: str
    backend: str
    model: str
    cached: bool
    input_tokens: int
    output_tokens: int
    latency_s: float
    provider_latency_s: float
    cost_usd: float
