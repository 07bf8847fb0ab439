"""The /v1 routes, one module-level ``APIRouter`` per resource, included by :func:`app.api.create_app`."""
