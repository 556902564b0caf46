"""Serving a trained policy to a robot over a network (``mavp serve``).

``protocol``: the msgpack wire format and the checks of an observation; ``assemble``: the
policy, pose source and runtime config of a run; ``session``: one robot's session (timestamps,
observation gaps, dry run) around a ``PolicyRunner``; ``server``: the websocket transport
(loopback by default, optional token); ``client``: the robot-side library. The protocol is
documented in ``docs/guide/serving.md``.
"""
