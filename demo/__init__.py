"""hapticalign.demo: ``hapticalign demo`` (= ``make demo``), a tool over the whole product.

It starts the simulated scene and the daemon as separate processes and checks what they publish
and record (``run``; ``summary``: the text it prints; ``restart``: the stored calibration published
again after a daemon restart).
It stands above both: it imports the daemon and the simulator, and nothing imports it.
"""
