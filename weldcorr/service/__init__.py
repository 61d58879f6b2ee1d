"""The cell service: FastAPI front end for capture, alignment and send (``create_app``)."""
