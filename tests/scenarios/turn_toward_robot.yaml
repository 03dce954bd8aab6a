name: turn-toward-robot
description: >-
  a person walks past the robot at 1.4 m/s, 1.8 m away, then turns at once and walks
  straight at it at 1.6 m/s (the worst case for a measured, directed human speed: the
  tracker's velocity lags the turn), waits at 0.9 m from the base, walks away
duration_s: 20
seed: 41
people:
  - name: turner
    start_m: [-3.5, 1.8]
    start_s: 2.0
    path:
      - {to_m: [0.4, 1.8], speed_m_s: 1.4}
      - {to_m: [0.4, 0.9], speed_m_s: 1.6}
      - {wait_s: 2.0}
      - {to_m: [0.4, 4.0], speed_m_s: 1.2}
    leave_at_end: true
