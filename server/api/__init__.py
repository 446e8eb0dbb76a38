"""The REST API: :func:`server.api.app.create_app` and one router per resource."""
