# The baseline of paper 002's Table I (Sinapov et al. 2014, its ref. [10]): hand-crafted features per
# modality (vision: bag of SIFT visual words + optical-flow histogram; audio: 10 x 10 spectrogram energy
# grid; haptic: 7 joint torques x 10 time bins), one SVM per modality with kernel and C chosen on the
# validation objects, combined weighted by each SVM's accuracy on the training objects (cross-validated).
defaults:
  - /svm_schema@_here_
  - _self_
name: svm
kind: svm
modalities: [vision, audio, haptic]
kernels: [linear, rbf]
C: [0.01, 0.1, 1.0, 10.0, 100.0]
gamma: scale
features:
  sift_keypoints: 50          # the strongest SIFT keypoints per 120x90 grey frame
  flow_orientations: 8        # Farneback flow: magnitude-weighted direction histogram per frame pair
  flow_pyr_scale: 0.5
  flow_levels: 3
  flow_winsize: 9
  flow_iterations: 3
  flow_time_bins: 10          # the pairs' histograms averaged in 10 equal time bins
  words: 200                  # visual words: k-means on the training objects' descriptors, per fold
  hellinger: true             # square root of the L1-normalised bag of words
  codebook_descriptors: 100000
  audio_time_bins: 10         # the original's 10 x 10 grid
  audio_freq_bins: 10
  haptic_time_bins: 10        # the original's 10 bins per joint
