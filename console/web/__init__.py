"""The operator's web faces: the FastAPI app and its routers, the viser view."""
