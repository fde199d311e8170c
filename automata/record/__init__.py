"""Recording: everything the car sees and does, as MCAP files Foxglove opens.

``schema`` names the topics, ``codec`` turns messages into JSON and back, ``writer`` records
without ever blocking the control loop, ``reader`` yields the records back in time order.
"""
