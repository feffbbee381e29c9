# The fixed split of the real (artist-made) characters in ../shared/data/characters, by design.
#
# Hand-written from ../shared/data/characters/SOURCES.md and ../shared/README.md, not from any
# network result: every pack with three or more designs has at least one design outside train,
# packs with one file are train, and a design's variants stay in one split so no test body is
# seen in training under another file name:
#   * KayKit 2.0 remodels are the KayKit 1.0 designs (new mesh, new rig); Rogue_Hooded is the
#     Rogue with a hood;
#   * mixamo_named's *Smooth files are smoothed copies of AnimatedWoman and Zombie;
#   * quaternius_rig's Male_* and Female_* are outfits on one male and one female base body.
# Result (56 files, 42 designs): train 39 files, val 8, test 9 (70 / 14 / 16 %).
# Keys are file paths relative to the rigged source's root; a file not listed here gets a
# stable hash split (characters.split_fractions) and is listed under missing.unlisted_character_files
# in the manifest.
designs:
  # KayKit Adventurers 1.0 + 2.0 (11 files, 5 designs)
  kaykit_barbarian: {split: train, files: [kaykit_adventurers/Barbarian.glb, kaykit_adventurers_2.0/Barbarian.glb]}
  kaykit_knight: {split: train, files: [kaykit_adventurers/Knight.glb, kaykit_adventurers_2.0/Knight.glb]}
  kaykit_rogue: {split: train, files: [kaykit_adventurers/Rogue.glb, kaykit_adventurers_2.0/Rogue.glb,
                                       kaykit_adventurers/Rogue_Hooded.glb, kaykit_adventurers_2.0/Rogue_Hooded.glb]}
  kaykit_ranger: {split: val, files: [kaykit_adventurers_2.0/Ranger.glb]}
  kaykit_mage: {split: test, files: [kaykit_adventurers/Mage.glb, kaykit_adventurers_2.0/Mage.glb]}
  # mixamo_named (5 files, 3 designs)
  mixamo_animated_woman: {split: train, files: [mixamo_named/AnimatedWoman.fbx, mixamo_named/AnimatedWomanSmooth.fbx]}
  mixamo_zombie: {split: val, files: [mixamo_named/Zombie.fbx, mixamo_named/ZombieSmooth.fbx]}
  mixamo_animated_human: {split: test, files: [mixamo_named/AnimatedHuman.fbx]}
  # quaternius_rig (12 files, 6 designs)
  qrig_male: {split: train, files: [quaternius_rig/Male_Casual.fbx, quaternius_rig/Male_LongSleeve.fbx,
                                    quaternius_rig/Male_Shirt.fbx, quaternius_rig/Male_Suit.fbx]}
  qrig_female: {split: train, files: [quaternius_rig/Female_Alternative.fbx, quaternius_rig/Female_Casual.fbx,
                                      quaternius_rig/Female_Dress.fbx, quaternius_rig/Female_TankTop.fbx]}
  qrig_robot: {split: train, files: [quaternius_rig/Robot.fbx]}
  qrig_goblin: {split: val, files: [quaternius_rig/Goblin.fbx]}
  qrig_cowboy: {split: test, files: [quaternius_rig/Cowboy.fbx]}
  qrig_alien: {split: test, files: [quaternius_rig/Alien.fbx]}
  # Quaternius Ultimate Animated Characters (8 files, 8 designs)
  uac_cow: {split: train, files: [quaternius_ultimate_animated_characters/Cow.gltf]}
  uac_cowboy_female: {split: train, files: [quaternius_ultimate_animated_characters/Cowboy_Female.gltf]}
  uac_cowboy_hair: {split: train, files: [quaternius_ultimate_animated_characters/Cowboy_Hair.gltf]}
  uac_kimono_female: {split: train, files: [quaternius_ultimate_animated_characters/Kimono_Female.gltf]}
  uac_knight_golden_male: {split: train, files: [quaternius_ultimate_animated_characters/Knight_Golden_Male.gltf]}
  uac_zombie_male: {split: train, files: [quaternius_ultimate_animated_characters/Zombie_Male.gltf]}
  uac_ninja_sand_female: {split: val, files: [quaternius_ultimate_animated_characters/Ninja_Sand_Female.gltf]}
  uac_zombie_female: {split: test, files: [quaternius_ultimate_animated_characters/Zombie_Female.gltf]}
  # Quaternius knight 2018 (1 file)
  knight_2018: {split: train, files: [quaternius_knight_2018/KnightCharacter.fbx]}
  # Quaternius fruit characters (5 files, 5 designs)
  fruit_avocado: {split: train, files: [quaternius_fruit_characters/Avocado.fbx]}
  fruit_banana: {split: train, files: [quaternius_fruit_characters/Banana.fbx]}
  fruit_pineapple: {split: train, files: [quaternius_fruit_characters/Pineapple.fbx]}
  fruit_peach: {split: val, files: [quaternius_fruit_characters/Peach.fbx]}
  fruit_watermelon: {split: test, files: [quaternius_fruit_characters/Watermelon.fbx]}
  # Quaternius Ultimate Modular Women, glTF (3 files) and GLB (6 files): one pack, 9 designs
  umw_adventurer: {split: train, files: [quaternius_ultimate_modular_women/Adventurer.gltf]}
  umw_witch: {split: train, files: [quaternius_ultimate_modular_women/Witch.gltf]}
  umw_scifi: {split: val, files: [quaternius_ultimate_modular_women/SciFi.gltf]}
  umw_casual: {split: train, files: [quaternius_ultimate_modular_women_glb/Casual.glb]}
  umw_medieval: {split: train, files: [quaternius_ultimate_modular_women_glb/Medieval.glb]}
  umw_suit: {split: train, files: [quaternius_ultimate_modular_women_glb/Suit.glb]}
  umw_worker: {split: train, files: [quaternius_ultimate_modular_women_glb/Worker.glb]}
  umw_punk: {split: val, files: [quaternius_ultimate_modular_women_glb/Punk.glb]}
  umw_formal: {split: test, files: [quaternius_ultimate_modular_women_glb/Formal.glb]}
  # Quaternius mech pack (3 files, 3 designs)
  mech_george: {split: train, files: [quaternius_mech_pack/George.glb]}
  mech_mike: {split: train, files: [quaternius_mech_pack/Mike.glb]}
  mech_stan: {split: test, files: [quaternius_mech_pack/Stan.glb]}
  # single-file packs
  cyberpunk_character: {split: train, files: [quaternius_cyberpunk_kit/Character.glb]}
  platformer_character: {split: train, files: [quaternius_platformer_game_kit/Character_HumanoidRig.glb]}
