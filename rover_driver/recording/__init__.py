"""MCAP logs of runs: the recorder the service writes through, and the reader the log
tools (``info``, ``plot``, ``replay``) use. Topic names and schemas: :mod:`.topics`."""
