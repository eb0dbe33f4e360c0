name: lift
folder: lift_slow
