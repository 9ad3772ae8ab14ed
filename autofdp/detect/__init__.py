"""Face landmarks in an image: MediaPipe's bundled models run through ``cv2.dnn``.

- :mod:`autofdp.detect.landmarks`: ``LandmarkDetector`` -> ``FaceLandmarks`` (478 points).
- :mod:`autofdp.detect.tflite`: ``load_tflite`` (the DNN engine chosen by what it returns).
"""
