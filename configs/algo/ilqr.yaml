# gpslab.algos.ILQR: iLQR (or DDP with second_order: true), thesis chapter 3.
# Every key is an ILQR constructor argument; a wrong key fails before any work starts.
name: ilqr
horizon: 137                 # N control steps; the env's episode length follows it
max_iter: 100
tol: 1.0e-06                 # stop when the relative cost change is below this
tol_grad: 1.0e-05
lambda_init: 1.0e-04         # Levenberg-Marquardt regulariser on Q_uu (3.3, 3.4)
lambda_min: 1.0e-09
lambda_max: 1.0e+10
lambda_factor: 10.0
lambda_schedule: multiplicative   # multiplicative | quadratic
armijo: 0.01                 # accept a step when actual >= armijo * expected improvement
step_thresholds: [0.1, 0.9]  # accepted alpha <= lo: lambda rises; >= hi: lambda falls
derivatives: auto            # auto (analytic if the env has them) | fd | analytic
fd_eps: 1.0e-05
second_order: false          # true: DDP (keep the f_xx, f_uu, f_ux terms)
control_limits: boxqp        # boxqp (inside the backward pass) | clamp
