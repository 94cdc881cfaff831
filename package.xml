<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>Nagata</name>
  <description>Turns CAD tool geometry into smooth FE contact surfaces: rule-sized meshes with exact CAD normals, exported as Nagata or degree-2 Bezier patches with their measured error.</description>
  <version>0.1.0</version>
  <date>2026-12-13</date>
  <maintainer email="nagata-wb@users.noreply.invalid">Nagata workbench developers</maintainer>
  <license file="LICENSE">LGPL-2.1-or-later</license>
  <depend>numpy</depend>
  <depend>gmsh</depend>
  <depend>scipy</depend>
  <freecadmin>0.20.0</freecadmin>
  <content>
    <workbench>
      <name>Nagata</name>
      <classname>NagataWorkbench</classname>
      <subdirectory>./</subdirectory>
      <icon>resources/icons/Nagata.svg</icon>
    </workbench>
  </content>
</package>
