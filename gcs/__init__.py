"""gcs-monitor: a terminal MAVLink ground station that shows a vehicle's estimate against its truth.

Every module takes pymavlink from gcs.mav, which makes sure it speaks MAVLink 2.
"""
