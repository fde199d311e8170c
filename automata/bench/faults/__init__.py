"""The fault matrix (`automata bench faults`): every fault of ``scenarios`` injected into the
real process on the wire bench (``matrix``, the operator's script in ``operator``), judged
against the safety goals (``analysis``) and tabled (``report``)."""
