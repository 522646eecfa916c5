"""The plant, the user's force, scenarios and the closed-loop simulator (``walker-sim``)."""
