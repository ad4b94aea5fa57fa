"""Pydantic models of the playground's REST and WebSocket API (shown in ``/docs``), one
module per feature, as the routers of ``app.web.routes``.

Field checks here catch malformed input (NaN, wrong types, out-of-range numbers, unknown
fields); :meth:`app.sim.config.LiveCfg.patched` then checks how the fields combine, so both
layers answer 422 with a message naming the problem. Names and ranges come from where they
are defined (the channel's receivers, the loop's predictors, the operator's leader modes).
"""
