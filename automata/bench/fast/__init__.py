"""Fast mode: the runtime's own control step drives the simulator on its virtual clock
(``mode``), and the paper's experiment on it (``experiment``, ``report``, ``plots``, ``pace``,
``seeds``, ``coverage``)."""
