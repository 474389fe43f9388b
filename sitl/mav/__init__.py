"""The only wire code of the vehicle: MAVLink 2 over UDP and TCP (pymavlink)."""
