# SPDX-License-Identifier: LGPL-2.1-or-later
"""Progress and cancel of a contact-surface recompute in the GUI.

The conversion runs in a worker thread (NagataWB.objects.feature._run_pumped) while the GUI
thread calls pump() every 50 ms: pump() shows the latest stage in a window-modal
QProgressDialog, processes events (the window repaints, Cancel can be clicked) and turns
a click into the flag that the pipeline's cancel callback reads at its next stage.
progress() and cancel() are called from the worker and touch no Qt object."""
import threading
import time

import FreeCADGui
from PySide import QtCore, QtGui

STEPS = 1000


class RecomputeProgress:
    def __init__(self, obj):
        self.dialog = QtGui.QProgressDialog("%s: starting" % obj.Label, "Cancel", 0, STEPS,
                                            FreeCADGui.getMainWindow())
        self.dialog.setWindowTitle("Nagata contact surface")
        self.dialog.setWindowModality(QtCore.Qt.WindowModal)
        self.dialog.setMinimumDuration(400)
        self.dialog.setAutoClose(False)
        self.dialog.setAutoReset(False)
        self.dialog.setValue(0)
        self.lock = threading.Lock()
        self.messages = []          # (seconds since start, message, fraction)
        self.latest = None
        self.cancelled = False
        self.started = time.monotonic()

    def progress(self, message, fraction):          # worker thread
        with self.lock:
            self.latest = (message, fraction)
            self.messages.append((round(time.monotonic() - self.started, 3), message, fraction))

    def cancel(self):                               # worker thread
        return self.cancelled

    def pump(self):                                 # GUI thread
        with self.lock:
            latest, self.latest = self.latest, None
        if latest is not None:
            self.dialog.setLabelText(latest[0])
            self.dialog.setValue(int(max(0.0, min(1.0, latest[1])) * STEPS))
        QtGui.QApplication.processEvents()
        if self.dialog.wasCanceled():
            self.cancelled = True

    def close(self):
        self.dialog.close()
        self.dialog.deleteLater()


def install():
    from NagataWB.objects import feature
    feature.set_progress_factory(RecomputeProgress)
