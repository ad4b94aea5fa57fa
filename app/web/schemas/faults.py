"""Network faults injected into the running loop."""

from __future__ import annotations

from pydantic import BaseModel, Field, StrictStr

from app.web.schemas.base import _Strict


class FaultIn(_Strict):
    spec: StrictStr = Field(
        description="outage:T:D, burst:T:D:P (T s from now, D s) or spike:P:MS (until cleared)"
    )


class FaultOut(BaseModel):
    spec: str
    kind: str
    window_s: list[float] | None = Field(
        description="[start, end] on the playground's clock (t of /api/state); null for a spike"
    )
