"""Operations: measuring and probing a served lab rather than serving it. The soak
(:mod:`~server.ops.soak`), the benches of the served lab (:mod:`~server.ops.bench`) with their
crowd of stream clients (:mod:`~server.ops.crowd`) and viser latency probe
(:mod:`~server.ops.viser_latency`), and the memory probe (:mod:`~server.ops.memory`)."""
