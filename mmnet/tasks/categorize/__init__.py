"""Object categorization from one behavior's video, audio and haptics (Tatiya & Sinapov, ICRA 2019)."""
