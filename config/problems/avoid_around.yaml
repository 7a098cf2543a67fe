# Obstacle avoidance (issue 3): a four-link arm (capsules 8 mm thick) bends around obstacles.
# `armctl solve config/problems/avoid_around.yaml --json` reports min_clearance over the whole
# path; `armctl render config/problems/avoid_around.yaml --out around.png --path` draws it.
problems:
  - name: squeeze
    arm: &arm4
      links:
        - {name: l1, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
        - {name: l2, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
        - {name: l3, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
        - {name: l4, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
    obstacles:
      - {center: [0.20, 0.20], radius: 0.04}
    start: [0.0, 0.3, 0.3, 0.3]
    targets:
      - {position: [0.0, 0.30]}
    solver: {margin: 0.01, avoidance: constraint}

  - name: behind-the-wall     # a local minimum: the planner finds the way over the wall
    arm: *arm4
    obstacles:
      - {point: [0.0, -0.02], normal: [0.0, 1.0]}               # the desk
      - {from: [0.24, -0.02], to: [0.24, 0.08], radius: 0.005}   # a wall standing on it
    start: [1.1, -0.2, -1.5, -0.9]
    targets:
      - {position: [0.30, 0.02]}
    solver: {margin: 0.01, avoidance: constraint, plan_nodes: 16000}

  - name: notch               # the target sits in a notch of three cups, open away from the arm
    arm: *arm4
    obstacles:
      - {center: [0.12, 0.22], radius: 0.025}
      - {center: [0.05, 0.29], radius: 0.025}
      - {center: [0.19, 0.29], radius: 0.025}
    start: [0.0, 0.0, 0.0, 0.0]
    targets:
      - {position: [0.12, 0.28]}
    solver: {margin: 0.01, avoidance: constraint}
