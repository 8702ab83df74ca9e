"""The operator API: REST routes, the fleet websocket and the console's static files."""
