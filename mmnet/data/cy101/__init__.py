"""CY101 (Sinapov et al. 2014): objects explored by 10 behaviors, video + audio + haptics (`layout`)."""
