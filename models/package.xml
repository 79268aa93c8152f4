<?xml version="1.0"?>
<package format="2">
  <name>tcbf_drake</name>
  <version>0.1.0</version>
  <description>Vehicle models and scenarios of tcbf-drake.</description>
  <maintainer email="tcbf-drake@example.com">tcbf-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
