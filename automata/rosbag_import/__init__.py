"""Rosbags of the paper's ROS stack as this project's recordings: ``automata import``.

``topic_map`` says which bag topic feeds which recording topic (UT Automata's names by
default), ``conversions`` turns one ROS message into one of ``automata.messages`` (pure),
``importer`` reads a bag with rosbags (ROS 1 ``.bag``, ROS 2 directories, ``.mcap``), checks
the rules and writes the recording, ``cli`` is the command. Nothing on the car imports this.
"""
