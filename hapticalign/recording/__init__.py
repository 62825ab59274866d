"""The session recording format: one home for what is recorded and how.

- ``topics``: every recorded topic's schema, encoder, decoder and pre-roll membership;
- ``metadata``: the ``hapticalign.session`` record each file starts with;
- ``writer``: ``SessionRecorder``, one MCAP file through the mcap library's own writer;
- ``reader``: ``read_recording``, the mcap library's readers, a cut file read to its last whole record;
- ``mcap_scan``: where the whole records of a file end (MCAP framing only);
- ``salvage``: a file a killed daemon left, made whole again;
- ``foxglove``, ``foxglove_scene``: Foxglove's well-known schemas, for the 3D view.

It sits at the bottom with the core: the daemon, collect mode, replay, the dataset builder and the
benches all use it, and it uses none of them.
"""
