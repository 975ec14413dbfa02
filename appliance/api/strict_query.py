"""Unknown and repeated query parameters are refused, not ignored: ``?fromat=png`` would
otherwise quietly return the default format, and ``?limit=1&limit=2`` one of the two."""

from __future__ import annotations

from fastapi import Request
from fastapi.exceptions import RequestValidationError


async def refuse_unknown_query_parameters(request: Request) -> None:  # async: no thread-pool hop per request
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None:
        return
    known = {param.alias for param in dependant.query_params}
    for dependency in dependant.dependencies:
        known |= {param.alias for param in dependency.query_params}
    unknown = sorted(set(request.query_params) - known)
    repeated = sorted(name for name in set(request.query_params) & known
                      if len(request.query_params.getlist(name)) > 1)
    if unknown or repeated:
        raise RequestValidationError([
            {"loc": ("query", name), "msg": f"unknown query parameter; this route takes {sorted(known) or 'none'}",
             "type": "extra_forbidden"}
            for name in unknown
        ] + [
            {"loc": ("query", name), "msg": "given more than once; give it once", "type": "repeated"}
            for name in repeated
        ])
