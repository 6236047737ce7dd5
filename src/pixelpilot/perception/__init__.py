"""Sensor front ends: the robot's object detector (torchvision Faster R-CNN trained from scratch on
rendered frames), its data set (frames + boxes from the segmentation render, folds over scenario
seeds), detection metrics (VOC AP@0.5, recall / precision at the operating threshold) and the
observation wrapper that feeds the detector's boxes to the DQN as a heat map channel.

Generic pieces (building and training a torchvision detector, box metrics) serve any world; code
that serves one world lives beside its task (the drone's face finder and refiner:
``pixelpilot.tasks.active_shooting.face_finder`` / ``face_refiner``). The replay / freeze "detector"
of the attack study is :mod:`pixelpilot.robustness.tamper_detector`.

torchvision is imported only when a detector is built or run, so importing pixelpilot stays fast.
"""
