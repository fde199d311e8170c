"""Seeing the car in Foxglove: the live WebSocket view of a running car and the layout that
opens ready (the recordings' drawn channels are in ``automata.record``)."""
