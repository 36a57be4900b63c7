"""The trainer daemon (`leopard trainer`): the LEOPARD loop as a resumable process fed by the
feedback server. `startup` checks the settings, `daemon` drives `trainer.loop.LeopardLoop`
with the server-backed `server_source.ServerFeedbackSource`, `checkpoint`/`state` make it
resumable, `retry` rides out server outages and `status` reports progress."""
