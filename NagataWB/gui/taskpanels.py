# SPDX-License-Identifier: LGPL-2.1-or-later
"""Task panels: the per-face report of a contact surface and the face-type analysis."""
import FreeCAD
import FreeCADGui
from PySide import QtCore, QtGui

from NagataWB.objects import feature
from NagataWB.gui import analyse, legend
from NagataWB.gui.viewprovider import ERROR_MAPS

FAILED_BRUSH = QtGui.QColor(255, 200, 200)


def _standard_button(button):
    try:
        return int(button)
    except TypeError:   # PySide6 enums
        return button.value


def _fmt(value):
    if value is None:
        return "-"
    if isinstance(value, float):
        return "%.4g" % value
    return str(value)


def jump_to_face(obj, index):
    """Select face `index` (1-based) of the contact surface on its source object and fit
    the 3D view to it; returns (source object, 'FaceN')."""
    entry = obj.FaceMap[index - 1]
    src, sub = feature.face_of(obj.Document, entry)
    if src is None:
        raise ValueError("%s: source of face %d (%s) is no longer in the document" % (obj.Label, index, entry))
    return select_face(src, sub)


def select_face(src, sub):
    if src.ViewObject is not None and not src.ViewObject.Visibility:
        src.ViewObject.Visibility = True
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(src, sub)
    FreeCADGui.SendMsgToActiveView("ViewSelection")
    return src, sub


def _table(headers):
    table = QtGui.QTableWidget(0, len(headers))
    table.setHorizontalHeaderLabels(headers)
    table.setEditTriggers(QtGui.QAbstractItemView.NoEditTriggers)
    table.setSelectionBehavior(QtGui.QAbstractItemView.SelectRows)
    table.setSelectionMode(QtGui.QAbstractItemView.SingleSelection)
    table.verticalHeader().setVisible(False)
    return table


def _fill_row(table, row, values, tips=None, brush=None):
    for col, val in enumerate(values):
        item = QtGui.QTableWidgetItem(_fmt(val))
        if tips:
            item.setToolTip(tips[col])
        if brush is not None:
            item.setBackground(brush)
        table.setItem(row, col, item)


class ReportPanel:
    """Status, totals, the error-map switch with its legend and one row per CAD face;
    double-click a row (or 'Show face') to select and fit that face of the source."""

    HEADERS = ["Face", "Source", "Type", "Patches", "Counts", "Pred. radial %", "Meas. radial %",
               "Pred. normal deg", "Meas. normal deg", "Meas. distance", "Status"]
    TIPS = ["Face index in the contact surface", "Source object and face", "Recognised surface type",
            "Patches on the face and their element type", "Elements per direction from the rules",
            "Radial error predicted by the sizing rule", "Largest radial error measured",
            "Normal error predicted by the sizing rule", "Largest normal error measured",
            "Largest distance measured", "ok, or why the face misses the tolerance"]

    def __init__(self, obj):
        self.obj = obj
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Nagata report: %s" % obj.Label)
        layout = QtGui.QVBoxLayout(self.form)
        self.summary = QtGui.QLabel()
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
        layout.addWidget(self.summary)
        row = QtGui.QHBoxLayout()
        row.addWidget(QtGui.QLabel("Error map:"))
        self.map_box = QtGui.QComboBox()
        self.map_box.addItems(ERROR_MAPS)
        self.map_box.setToolTip("Colour the surface by its error against the CAD faces")
        row.addWidget(self.map_box)
        layout.addLayout(row)
        self.legend = legend.ErrorScaleLegend()
        layout.addWidget(self.legend)
        self.table = _table(self.HEADERS)
        self.table.cellDoubleClicked.connect(lambda r, c: self.show_face(r))
        layout.addWidget(self.table)
        self.show_button = QtGui.QPushButton("Show face")
        self.show_button.setToolTip("Select the face of the current row on its source object and fit the view")
        self.show_button.clicked.connect(lambda: self.show_face(self.table.currentRow()))
        layout.addWidget(self.show_button)
        vobj = obj.ViewObject
        if vobj is not None and "ErrorMap" in vobj.PropertiesList:
            self.map_box.setCurrentIndex(ERROR_MAPS.index(str(vobj.ErrorMap)))
        self.map_box.currentIndexChanged.connect(self.set_error_map)
        self.refresh()

    def rows(self):
        """One tuple per face: the values shown in the table (also used by the tests)."""
        report = feature.contact_report(self.obj)
        out = []
        for f in report.get("faces") or []:
            idx = int(f["index"])
            pred = f.get("predicted") or {}
            meas = f.get("measured") or {}
            counts = " x ".join(str(v) for v in (f.get("counts") or {}).values())
            source = self.obj.FaceMap[idx - 1] if 0 < idx <= len(self.obj.FaceMap) else "?"
            out.append((idx, source, f.get("type"), "%s %s" % (f.get("patches", "-"), f.get("element", "")),
                        counts or "-", pred.get("max_abs_radial_percent", pred.get("max_radial_percent")),
                        meas.get("max_radial_percent"), pred.get("max_normal_deg"),
                        meas.get("max_normal_deg"), meas.get("max_distance"), f.get("status")))
        return out

    def refresh(self):
        obj = self.obj
        self.summary.setText(
            "<b>%s</b><br>%d patches (%d tri, %d quad), %d nodes, %d face(s), %d missed<br>"
            "measured max: radial %.4g %% (tol %s), normal %.4g deg (tol %s), distance %.4g (tol %s)"
            % (obj.Status, obj.PatchCount, obj.TriangleCount, obj.QuadCount, obj.NodeCount, obj.FaceCount,
               obj.FacesMissed, obj.MaxRadialPercent, _fmt(obj.RadialPercent or None), obj.MaxNormalDeg,
               _fmt(obj.NormalDeg or None), obj.MaxDistance, _fmt(obj.Distance.Value or None)))
        rows = self.rows()
        self.table.setRowCount(len(rows))
        for r, values in enumerate(rows):
            _fill_row(self.table, r, values, self.TIPS, FAILED_BRUSH if values[-1] == "failed" else None)
        self.table.resizeColumnsToContents()
        self.update_legend()

    def update_legend(self):
        vp = getattr(self.obj.ViewObject, "Proxy", None)
        rng = getattr(vp, "range", None)
        if rng is None:
            self.legend.set_range("", None, "")
        else:
            self.legend.set_range(rng[3], rng[1], rng[2])

    def set_error_map(self, index):
        mode = ERROR_MAPS[index]
        FreeCADGui.doCommand("Gui.ActiveDocument.getObject(%r).ErrorMap = %r" % (self.obj.Name, mode))
        self.update_legend()

    def show_face(self, row):
        if row < 0 or row >= self.table.rowCount():
            return None
        index = int(self.table.item(row, 0).text())
        return jump_to_face(self.obj, index)

    def getStandardButtons(self):
        return _standard_button(QtGui.QDialogButtonBox.Close)

    def reject(self):
        FreeCADGui.Control.closeDialog()
        if FreeCADGui.ActiveDocument is not None and FreeCADGui.ActiveDocument.getInEdit() is not None:
            FreeCADGui.ActiveDocument.resetEdit()
        return True

    def accept(self):
        return self.reject()


class AnalysePanel:
    """Legend of the face types and a table of every analysed face with its parameters."""

    HEADERS = ["Object", "Face", "Type", "Parameters"]

    def __init__(self, results):
        self.results = results   # [(obj, [FaceInfo], previous DiffuseColor)]
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Nagata: face analysis")
        layout = QtGui.QVBoxLayout(self.form)
        counts = {}
        for _, infos, _ in results:
            for info in infos:
                counts[info.kind] = counts.get(info.kind, 0) + 1
        self.counts = counts
        layout.addWidget(QtGui.QLabel("Face types:"))
        layout.addWidget(legend.KindLegend(counts, analyse.kind_colour))
        self.table = _table(self.HEADERS)
        layout.addWidget(self.table)
        self.entries = []
        for obj, infos, _ in results:
            for i, info in enumerate(infos):
                self.entries.append((obj, "Face%d" % (i + 1), info))
        self.table.setRowCount(len(self.entries))
        for r, (obj, sub, info) in enumerate(self.entries):
            _fill_row(self.table, r, (obj.Label, sub, info.kind, analyse.format_params(info.params)))
            self.table.item(r, 2).setIcon(legend.swatch(analyse.kind_colour(info.kind)))
        self.table.resizeColumnsToContents()
        self.table.cellDoubleClicked.connect(lambda r, c: self.show_face(r))

    def show_face(self, row):
        obj, sub, _ = self.entries[row]
        return select_face(obj, sub)

    def restore_colours(self):
        for obj, _, old in self.results:
            try:
                obj.ViewObject.DiffuseColor = old
            except Exception as exc:   # the object was deleted meanwhile
                FreeCAD.Console.PrintWarning("Nagata: cannot restore colours of %s (%s)\n" % (obj, exc))

    def getStandardButtons(self):
        return _standard_button(QtGui.QDialogButtonBox.Close)

    def reject(self):
        self.restore_colours()
        FreeCADGui.Control.closeDialog()
        return True

    def accept(self):
        return self.reject()
