"""FaceSynth Detector: carries MediaPipe's face mesh (as wheels) into Blender's Python.

It registers nothing itself: FaceSynth's "Detect Features" (``facesynth.detect_features``)
imports ``mediapipe`` through the core (``core.detect``), which works once this extension's
wheels are installed. Disabling or removing this extension takes the wheels away again.
"""
DETECTOR = "mediapipe==0.10.14 (face_detection_full_range_sparse.tflite, face_detection_short_range.tflite, face_landmark.tflite)"


def register():
    pass


def unregister():
    pass
