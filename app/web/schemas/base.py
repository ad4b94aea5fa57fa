"""What the models share: the strict base of every request model, a point in space."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    # NaN and infinity are refused here (pydantic accepts them for floats by default), a
    # misspelt field is an error rather than silently ignored, and the Strict* scalar types
    # refuse a number sent as a string ("0.3") or a bool sent as 1.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
