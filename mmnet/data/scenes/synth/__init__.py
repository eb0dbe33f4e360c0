"""The synthetic tabletop scenes generator (`mmnet.data.scenes.synth.generate`)."""
