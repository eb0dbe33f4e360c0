name: grasp
folder: grasp
