# iLQR starts from a constant torque (thesis 3.5.2 uses 2 N m).
kind: constant
value: 2.0
