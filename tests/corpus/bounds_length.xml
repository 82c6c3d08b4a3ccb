<?xml version="1.0" encoding="utf-8"?>
<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" author="dagmap corpus" affiliation="" source="" benchmarkID="ZAM_Corpus-1" date="2026-12-17">
  <lanelet id="10">
    <leftBound>
      <point><x>0.0</x><y>3.5</y></point>
      <point><x>50.0</x><y>3.5</y></point>
      <point><x>100.0</x><y>3.5</y></point>
      <lineMarking>solid</lineMarking>
    </leftBound>
    <rightBound>
      <point><x>0.0</x><y>0.0</y></point>
      <point><x>100.0</x><y>0.0</y></point>
      <lineMarking>solid</lineMarking>
    </rightBound>
    <laneletType>interstate</laneletType>
  </lanelet>
</commonRoad>
