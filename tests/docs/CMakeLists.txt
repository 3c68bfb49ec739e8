# The manual holds together (docs/, README.md): each test is a script of this folder, a few
# seconds at most.
#   ctest -R '^Docs\.'
# No file refers to material outside the repository (the folder beside the checkout and the
# sheets the first authors worked from): every such reference points to a page of docs/.
add_test(NAME Docs.SelfContained COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/self_contained_test.sh ${CMAKE_SOURCE_DIR})
# docs/configuration.md is exactly what `atc run --help-markdown` prints from the key table.
add_test(NAME Docs.ConfigurationIsGenerated
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/configuration_doc_test.sh $<TARGET_FILE:atc> ${CMAKE_SOURCE_DIR})
# README.md: at most 300 lines, exactly the two Quick start commands; every link of README.md and
# docs/*.md resolves; docs/index.md links every page.
add_test(NAME Docs.ReadmeQuickStartAndLinks
         COMMAND ${ATC_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_readme.py ${CMAKE_SOURCE_DIR})
set_tests_properties(Docs.SelfContained Docs.ConfigurationIsGenerated Docs.ReadmeQuickStartAndLinks PROPERTIES TIMEOUT 60)
