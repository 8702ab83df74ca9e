"""Pure control stages of the server: PID, position → attitude → rate cascade, mixer, estimator,
predictor, and the vectorised fleet controller the engine calls (see :mod:`app.control.fleet`)."""
