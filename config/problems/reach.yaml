# Three problems on the docs/reference.md example arm: a reachable target, one beyond reach (the arm
# ends stretched toward it and reports the distance left), and a hold target.
problems:
  - name: reach-hand
    arm:
      links:
        - {name: upper, length: 0.10, limits: [-2.6, 2.6]}
        - {name: fore,  length: 0.10, limits: [-2.6, 2.6]}
        - {name: hand,  length: 0.06, parent: fore, radius: 0.01}
    start: [0.0, 0.6, 0.6]
    targets:
      - {link: hand, position: [0.15, 0.10]}
    solver: {method: dls, damping: 0.05, tolerance: 1.0e-4, max_iterations: 300}

  - name: out-of-reach
    arm:
      links: [0.10, 0.10, 0.06]
    start: [0.0, 0.6, 0.6]
    targets:
      - {position: [0.40, 0.20]}

  - name: hold-elbow
    arm:
      links:
        - {name: upper, length: 0.10, limits: [-2.6, 2.6]}
        - {name: fore,  length: 0.10, limits: [-2.6, 2.6]}
        - {name: hand,  length: 0.06, limits: [-2.6, 2.6]}
    start: [0.3, 0.6, 0.6]
    targets:
      - {link: upper, position: hold}
      - {link: hand, position: [0.05, 0.18]}
    solver: {method: sdls}
