"""Tabletop sorting scenes (audio-visual robotic sorting, Secs. 6.3-7): images, boxes, instructions."""
