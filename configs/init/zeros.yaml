# iLQR starts from zero torque.
kind: zeros
