# The paper's classical method: one 3-state left-to-right HMM per label (6 sub-actions + garbage),
# Gaussian emissions, Baum-Welch; isolated classification by the maximum forward likelihood and
# continuous segmentation by Viterbi through the free-loop composite. Audio a[1..5] by default;
# model.modalities=[audio,pose] is the paper's early fusion O_t = [a_t, d_t].
defaults:
  - /segmenter_schema@_here_
  - _self_
name: hmm
kind: hmm
modalities: [audio]
fusion: early
hmm:
  states: 3
  emission: full        # the paper: a single multivariate Gaussian per state
  components: 1
  covariance: diag
  iterations: 20
  tol: 1e-4
  min_covar: 1e-3
  exit_prob: 0.05
  pair_specific: true
  grammar: false
