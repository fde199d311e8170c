"""The training box: recordings -> dataset -> torch networks -> a verified ONNX model + card.

Runs on any machine with torch, never on the car; this is the only package that imports
torch, and only inside the modules that train or export (``dataset``, ``evaluate`` and ``cli``
do not).
"""
