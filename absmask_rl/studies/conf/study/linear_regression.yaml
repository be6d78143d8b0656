# Study A (§6.1, Appendix B, Fig. 3): gradient dynamics of linear models with a distractor.
name: linear_regression
update: expected      # expected: closed-form expected updates (Eq. 7, 9, 11); sampled: autograd on a batch
slope: 5.0            # m in Y = m X + c
intercept: -5.0       # c in Y = m X + c
step_size: 0.01       # eta
steps: 20000          # gradient steps
n_seeds: 50
batch_size: 5000      # fresh points per step (sampled mode only)
eval_points: 5000     # fixed points per seed on which the reported MSE is computed
temperature: 1.0      # T in sigma(T phi); the paper's Eq. 10-11 have T = 1
thresholds: [0.01, 0.0001]  # losses whose first-crossing steps summary.json reports
