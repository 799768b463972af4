"""
The contract of the team_control graph, without rclpy: what every side agrees on.

Topic names and frames (:mod:`.names`), plan units ↔ flight units and stamps ↔ steps
(:mod:`.units`), the CDR of the per-step messages (:mod:`.cdr`), the plan label
(:mod:`.plan_info`), the bag's custom data keys (:mod:`.bag_keys`) and the
/team/flight_status layout (:mod:`.flight_status`). It imports only the numerics and
the scenario, so the nodes, the bag reader and ``fly`` share it.
"""
